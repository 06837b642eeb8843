"""Reading the kit's files safely, and recording paths that still mean something elsewhere.

Every layer reads files that a crash, a full disk or a half-finished copy can leave truncated:
sample files and teacher caches (HDF5), checkpoints and exported models (``torch.save``). Read
raw, such a file fails deep inside h5py or torch with a message that names neither the file nor
what to do. The functions here turn that into one :class:`CorruptFileError` (a ``ValueError``)
naming the file, what it was meant to be and the remedy; the callers decide whether that is fatal
(a sample file, an exported model) or means "rebuild" (a cache, a training checkpoint).

A checkpoint, an exported model or a frame teacher from elsewhere is read with
``torch.load(..., weights_only=True)``: it can hold tensors, dicts, lists, strings and numbers,
never code. A pickle that would import or call anything else is refused with
:class:`UnsafeFileError` before any of it runs. :func:`check_output_path` refuses, before any
work, an output path that is a folder, a file the kit would overwrite that is not one of its
checkpoints (a sample file, a text file), or a path inside the kit's bundled ``data/`` folder
without ``--force``. :func:`atomic_save` removes the temporary files that killed writers of the
same file left behind.

The last job is the run record: ``results/run.json`` must not store this machine's absolute
paths, so :func:`portable_path` writes a path relative to the working directory, or, for a file
outside it, its name and a hash of its bytes.
"""
from __future__ import annotations

import contextlib
import glob
import gzip
import hashlib
import io
import os
import pickle
import pickletools
import re
import shlex
import struct
import warnings
import zipfile
from pathlib import Path

import h5py
import torch

from . import DATA_DIR


class CorruptFileError(ValueError):
    """A file exists but cannot be read whole (truncated, garbage, not what it should be).

    The message names the file, what it was meant to be and what to do about it.
    """


class ForeignFileError(ValueError):
    """A path the kit would read or overwrite holds something that is not one of its files.

    A folder, a sample file or a text file where a checkpoint should be, or a pickle that would run
    code. Unlike a :class:`CorruptFileError` it is never set aside or rebuilt: it is not the kit's
    to move. The message names the file, what it is and what to do.
    """


class ProtectedPathError(PermissionError):
    """A command would write into the kit's bundled ``data/`` folder without the flag that allows it.

    The message names the path and the flag (``--force``).
    """


class UnsafeFileError(ForeignFileError):
    """A torch file whose pickle would import or call something besides tensors and plain values.

    ``torch.load(..., weights_only=True)`` refused it before unpickling any object, so nothing in
    it ran. The kit never writes such a file.
    """


# What torch.load raises on a truncated or garbage file: a cut zip archive (RuntimeError from
# its zip reader, or OSError "Invalid argument"), a legacy pickle cut short (EOFError,
# UnpicklingError) or random bytes. PermissionError (an OSError too) is not corruption: it passes.
_TORCH_READ_ERRORS = (RuntimeError, OSError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError,
                      IndexError, KeyError, AttributeError, ImportError, UnicodeDecodeError, struct.error)


GZIP_MAGIC = b"\x1f\x8b"
ZIP_MAGIC = b"PK\x03\x04"          # torch.save's default format is a zip archive holding data.pkl
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
# torch's message when weights_only=True meets a global it does not allow, e.g. "GLOBAL posix.system"
_WEIGHTS_ONLY_REFUSAL = "Weights only load failed"
_REFUSED_GLOBAL = re.compile(r"GLOBAL ([\w.]+)")


def _imports_in_pickle(path) -> list[str]:
    """The ``module.name`` globals a plain pickle file would import, read without unpickling.

    Only the opcodes are read (:func:`pickletools.genops` builds no object); a stream that breaks
    off stops the scan with what was found so far.
    """
    found, strings = [], []
    try:
        with open(path, "rb") as f:
            for op, arg, _ in pickletools.genops(f):
                if op.name in ("GLOBAL", "INST"):
                    found.append(str(arg).replace(" ", "."))
                elif op.name == "STACK_GLOBAL" and len(strings) >= 2:
                    found.append(f"{strings[-2]}.{strings[-1]}")
                elif isinstance(arg, str):
                    strings.append(arg)
    except Exception:          # noqa: BLE001  (garbage or a stream cut short: what was read is enough)
        pass
    return found


def _refused_globals(path, err: Exception) -> list[str] | None:
    """What a pickle that ``weights_only`` refused would have imported, or None when the refusal
    is about bytes that are no pickle of objects at all (garbage, a truncated file)."""
    names = _REFUSED_GLOBAL.findall(str(err))
    if names:
        return names
    with open(path, "rb") as f:
        plain_pickle = f.read(1) == b"\x80"
    allowed = _allowed_globals()
    names = [n for n in _imports_in_pickle(path) if n not in allowed] if plain_pickle else []
    return names or None


def _allowed_globals() -> set[str]:
    """The globals ``weights_only`` allows (torch's tensor rebuilders, OrderedDict, ...): a plain
    checkpoint names them, so they alone never make a file unsafe."""
    allowed = getattr(getattr(torch, "_weights_only_unpickler", None), "_get_allowed_globals", None)
    return set(allowed()) if allowed is not None else set()


def _unsafe_file_error(path, what: str, remedy: str, names: list[str]) -> UnsafeFileError:
    calls = ", ".join(f"`{n}`" for n in dict.fromkeys(names))
    return UnsafeFileError(f"{what} {path} is a pickle that would import or call {calls} when loaded; it was "
                           f"refused before anything in it ran. The kit never writes such a file, so it is not "
                           f"one of the kit's: delete it or move it away (if you trust where it came from and "
                           f"need its tensors, save them again with torch.save as plain dicts); {remedy}")


def load_torch_file(path, what: str, remedy: str):
    """``torch.load(path, weights_only=True)`` on CPU (a gzip-compressed file too), or a clear error
    naming the file and the remedy.

    ``weights_only=True``: the file may hold tensors, dicts, lists, tuples, strings, numbers, bools
    and None (everything the kit saves), and a pickle that would import or call anything else is
    refused before any object is built, so a checkpoint from elsewhere can never run code.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file should be, for the message (``"training checkpoint"``).
    remedy : str
        What the user should do, for the message (``"delete it and rerun the training"``).

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    UnsafeFileError
        It is a pickle that would import or call code (nothing in it ran).
    CorruptFileError
        It exists but torch cannot read it (truncated, garbage).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{what} {path} does not exist; {remedy}")
    try:
        with open(path, "rb") as f:
            gzipped = f.read(2) == GZIP_MAGIC
        if gzipped:        # a bundled file compressed to fit data/synthetic/'s budget (``gzip -9 -n``)
            with gzip.open(path, "rb") as f:
                return torch.load(io.BytesIO(f.read()), map_location="cpu", weights_only=True)
        return torch.load(path, map_location="cpu", weights_only=True)
    except PermissionError:
        raise
    except _TORCH_READ_ERRORS as err:
        refusal = torch_read_error(path, what, remedy, err)
        # torch's own message for a refused pickle suggests turning the safe loader off: not shown
        raise refusal from (None if isinstance(refusal, UnsafeFileError) else err)


def torch_read_error(path, what: str, remedy: str, err: Exception) -> ValueError:
    """The error to raise for ``err``, which ``torch.load(path, weights_only=True)`` raised.

    :class:`UnsafeFileError` when ``weights_only`` refused a pickle that would import something
    (nothing in it ran), else :class:`CorruptFileError` (truncated, garbage). For readers that call
    a library's loader (open_clip's) rather than :func:`load_torch_file`.
    """
    refused = (_refused_globals(path, err) if isinstance(err, pickle.UnpicklingError)
               and _WEIGHTS_ONLY_REFUSAL in str(err) else None)
    if refused:
        return _unsafe_file_error(path, what, remedy, refused)
    detail = ("bytes that are no pickle of tensors and plain values" if _WEIGHTS_ONLY_REFUSAL in str(err)
              else str(err).splitlines()[0][:160] if str(err) else "no detail")
    return CorruptFileError(f"{what} {path} is truncated or corrupt ({type(err).__name__}: {detail}); {remedy}")


def not_a_torch_file(path) -> str | None:
    """What ``path`` is when it is plainly not a torch file (``"an HDF5 file"``), else None.

    A torch file starts as a zip archive holding ``data.pkl`` (torch.save's format), a pickle
    (the legacy format) or gzip (a compressed bundled model); an empty file, or one cut short, may
    still be a checkpoint whose write was interrupted. Anything else (an HDF5 sample file or cache,
    a text file, a zip of something else such as an ``.npz``) is not, and is never set aside or
    overwritten as if it were. Only reads the first bytes (and a zip's table of contents).
    """
    with open(path, "rb") as f:
        head = f.read(8)
    if head == b"" or head.startswith((GZIP_MAGIC, b"\x80")):
        return None
    if head.startswith(HDF5_MAGIC):
        return "an HDF5 file (a sample file or a teacher cache)"
    if head.startswith(ZIP_MAGIC):
        try:
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
        except (zipfile.BadZipFile, OSError):
            return None                                # a zip cut short: perhaps a checkpoint's
        return None if any(n.endswith("data.pkl") for n in names) else "a zip archive that is not a torch file"
    try:
        head.decode("utf-8")
        return "a text file"
    except UnicodeDecodeError:
        return f"not a torch file (it starts with {head!r})"


def open_h5(path, what: str, remedy: str) -> h5py.File:
    """``h5py.File(path, "r")``, or a clear error naming the file and the remedy.

    HDF5 stores its superblock's idea of the file length, so a truncated file fails here
    ("truncated file: eof = ...") rather than later on a half-read dataset.

    Raises
    ------
    FileNotFoundError, CorruptFileError
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{what} {path} does not exist; {remedy}")
    try:
        return h5py.File(path, "r")
    except OSError as err:
        raise CorruptFileError(f"{what} {path} is truncated or not a readable HDF5 file ({err}); {remedy}") from err


def partial_path(path, suffix: str = "") -> Path:
    """The temporary name :func:`atomic_save` writes to: ``<name>.<pid>.partial<suffix>`` beside ``path``.

    The process id makes it unique per process, so two processes saving the same file at once
    (two shards of a study, two ranks of a distributed run) never write into one temporary file.
    ``suffix`` is for writers that insist on an extension (``np.savez`` appends ``.npz`` otherwise).
    """
    path = Path(path)
    return path.with_name(f"{path.name}.{os.getpid()}.partial{suffix}")


def leftover_partials(path) -> list[Path]:
    """The temporary files an interrupted :func:`atomic_save` of ``path`` left beside it (any process), sorted.

    A write stopped by an error or Ctrl-C removes its own; a process that was killed cannot, and
    its file says that the write never finished.
    """
    path = Path(path)
    return sorted(path.parent.glob(f"{glob.escape(path.name)}.*.partial*"))


_PARTIAL_PID = re.compile(r"\.(\d+)\.partial")   # after the file name: ".<pid>.partial<suffix>"


def _process_is_running(pid: int) -> bool:
    """Whether a process with this id runs on this machine (signal 0 checks without sending anything)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:                 # it runs, as another user
        pass
    return True


def remove_dead_partials(path) -> list[Path]:
    """Remove the temporary files of ``path`` whose writer is no longer running; return them.

    A process killed while it wrote (``kill -9``, SIGTERM, a power cut) cannot remove its
    ``<name>.<pid>.partial`` file (:func:`partial_path`), which can be as large as the file itself
    (a teacher cache: hundreds of MB). The next writer of the same file calls this first
    (:func:`atomic_save` does). A file whose process id is still running is left alone: another
    writer is at work (two shards, two ranks). Process ids are this machine's; a file system shared
    by several machines could hold another machine's live writer, which this cannot see.
    """
    removed = []
    for leftover in leftover_partials(path):
        found = _PARTIAL_PID.match(leftover.name[len(Path(path).name):])
        if found is None or _process_is_running(int(found.group(1))):
            continue
        try:
            leftover.unlink()
        except FileNotFoundError:           # another writer removed it first
            continue
        removed.append(leftover)
    return removed


@contextlib.contextmanager
def atomic_save(path, suffix: str = ""):
    """Write ``path`` whole or not at all: the one atomic writer of the kit.

    Yields the temporary path (:func:`partial_path`); write the file there. When the block ends
    normally the file is renamed onto ``path`` with ``os.replace`` (atomic on one file system), so
    a reader sees the old file or the new one, never half of one. When the block raises (an error,
    Ctrl-C) the temporary file is removed and ``path`` is left as it was. Parent folders are made,
    and the temporary files of earlier writers of ``path`` that were killed are removed first
    (:func:`remove_dead_partials`).

    Example
    -------
    >>> with atomic_save("results/summary.json") as tmp:      # doctest: +SKIP
    ...     tmp.write_text(json.dumps(summary))
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_dead_partials(path)
    tmp = partial_path(path, suffix)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


def set_aside(path) -> Path:
    """Rename an unreadable file to ``<name>.corrupt`` (replacing an older one) and return the new path.

    Its name is free for a rebuilt file, and its bytes stay there to inspect: nothing is deleted.
    """
    path = Path(path)
    aside = path.with_name(path.name + ".corrupt")
    os.replace(path, aside)
    return aside


def load_or_set_aside(path, load, what: str):
    """``load(path)`` for a file a run may resume from; ``None`` when there is nothing usable.

    Missing: ``None``. Unreadable (``load`` raises :class:`CorruptFileError`): the file is set aside
    as ``<name>.corrupt`` (:func:`set_aside`), a warning names both, and ``None`` is returned, so the
    caller starts afresh instead of half-using it. A folder, or a file that is plainly not a torch
    file (:func:`not_a_torch_file`: a sample file, a text file) is refused with
    :class:`ForeignFileError`, and a pickle that would run code with :class:`UnsafeFileError`: those
    files are left where they are. Any other error (e.g. a readable file of another kind) propagates:
    that file is not ours to move.
    """
    path = Path(path)
    if not path.exists():
        return None
    if path.is_dir():
        raise ForeignFileError(f"the {what}'s checkpoint {path} is a folder; give the path of a file "
                               f"(e.g. {path / 'run.pt'})")
    kind = not_a_torch_file(path)
    if kind is not None:
        raise ForeignFileError(f"the {what}'s checkpoint {path} is {kind}, not a checkpoint; it was left as it is: "
                               "choose another checkpoint path (the kit writes its checkpoint there)")
    try:
        return load(path)
    except CorruptFileError as err:
        try:
            aside = set_aside(path)
        except FileNotFoundError:   # another process of the same run (distributed) moved it first
            aside = path.with_name(path.name + ".corrupt")
        warnings.warn(f"{err}. Set aside as {aside} (nothing deleted); the {what} starts afresh", stacklevel=2)
        return None


def inside_kit_data(path) -> bool:
    """Whether ``path`` is the kit's bundled ``data/`` folder (``data/synthetic/``,
    ``data/annotation_free/``, ...) or anything under it, links resolved."""
    resolved, root = Path(path).resolve(), DATA_DIR.parent.resolve()
    return resolved == root or root in resolved.parents


def check_output_path(path, *, what: str, force: bool = False, checkpoint: bool = False,
                      folder: bool = False, flag: str = "--force") -> None:
    """Refuse, before any work, an output path the kit must not write.

    Parameters
    ----------
    path : str or Path or None
        Where the command would write (None: nothing to check).
    what : str
        The option or role, for the message (``"--checkpoint"``, ``"--export"``).
    force : bool
        The user asked to write into the kit's ``data/`` folder on purpose.
    checkpoint : bool
        ``path`` is a torch file the kit writes and may read back (a checkpoint, an exported
        model): an existing file there must be one (:func:`not_a_torch_file`), never a sample
        file or a text file, which would be overwritten or set aside.
    folder : bool
        ``path`` is a folder (``--out``): an existing file there is refused; otherwise an existing
        folder is.
    flag : str
        The option that allows writing into ``data/`` (named in the message).

    Raises
    ------
    ForeignFileError
        ``path`` is a folder where a file goes (or a file where a folder goes), or a checkpoint
        path that holds something else. ``force`` does not lift this: that file is not the kit's.
    ProtectedPathError
        A ``PermissionError``: ``path`` is inside the kit's bundled ``data/`` folder and ``force``
        is False; the message says which flag allows it.
    """
    if path is None:
        return
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise ForeignFileError(f"{what} {path} is a file, not a folder; give a folder (it is made if missing)")
    if not folder and path.is_dir():
        raise ForeignFileError(f"{what} {path} is a folder; give the path of a file (e.g. {path / 'run.pt'})"
                               if checkpoint else f"{what} {path} is a folder; give the path of a file")
    if checkpoint and path.is_file():
        kind = not_a_torch_file(path)
        if kind is not None:
            raise ForeignFileError(f"{what} {path} is {kind}, not a checkpoint or model file; it was left as it "
                                   "is: choose another path (the kit would write its file there)")
    if inside_kit_data(path) and not force:
        raise ProtectedPathError(f"{what} {path} is inside the kit's bundled data folder {DATA_DIR.parent.resolve()}, whose "
                                 f"files the README, docs and notebooks quote; add {flag} to replace them on "
                                 "purpose, or write somewhere else")


def file_sha256(path, chunk_bytes: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB chunks (a large sample file never sits in memory)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk_bytes), b""):
            h.update(block)
    return h.hexdigest()


def portable_path(path, base=None) -> str:
    """A path as a run record should store it: meaningful on another machine.

    Parameters
    ----------
    path : str or Path
    base : str or Path, optional
        The working directory (default ``os.getcwd()``).

    Returns
    -------
    str
        A relative path stays as given. An absolute path inside ``base`` becomes relative to it
        (``results/checkpoints/x.pt``). One outside ``base`` becomes its file name, plus the first
        16 hex digits of its sha256 when it is a file (``train.h5 (sha256:0123456789abcdef)``),
        which identifies the data without saying where this machine kept it.
    """
    p = Path(path)
    if not p.is_absolute():
        return p.as_posix()
    root = Path(base if base is not None else os.getcwd()).resolve()
    try:
        return p.resolve().relative_to(root).as_posix()
    except ValueError:
        pass
    return f"{p.name} (sha256:{file_sha256(p)[:16]})" if p.is_file() else p.name


def portable_record(obj, base=None):
    """``obj`` (nested dicts, lists, tuples, scalars) with every absolute-path string made portable
    by :func:`portable_path`; other values unchanged. Tuples come back as lists (as JSON has them)."""
    if isinstance(obj, dict):
        return {k: portable_record(v, base) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [portable_record(v, base) for v in obj]
    if isinstance(obj, Path) or (isinstance(obj, str) and "\n" not in obj and os.path.isabs(obj)):
        return portable_path(obj, base)
    return obj


def portable_command(command: str | None, base=None) -> str | None:
    """A shell command with every absolute-path argument (also ``--opt=/path``) made portable."""
    if command is None:
        return None
    words = []
    for word in shlex.split(command):
        opt, eq, value = word.partition("=") if word.startswith("--") else ("", "", word)
        if os.path.isabs(value):
            value = portable_path(value, base)
        words.append(f"{opt}{eq}{value}")
    return shlex.join(words)


__all__ = ["CorruptFileError", "ForeignFileError", "UnsafeFileError", "ProtectedPathError", "load_torch_file",
           "torch_read_error", "not_a_torch_file", "open_h5", "partial_path", "atomic_save", "leftover_partials",
           "remove_dead_partials", "set_aside", "inside_kit_data", "check_output_path",
           "load_or_set_aside", "file_sha256", "portable_path", "portable_record", "portable_command"]
