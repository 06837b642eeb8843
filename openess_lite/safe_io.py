"""Reading the kit's files safely, and recording paths that still mean something elsewhere.

Every layer reads files that a crash, a full disk or a half-finished copy can leave truncated:
sample files and teacher caches (HDF5), checkpoints and exported models (``torch.save``). Read
raw, such a file fails deep inside h5py or torch with a message that names neither the file nor
what to do. The functions here turn that into one :class:`CorruptFileError` (a ``ValueError``)
naming the file, what it was meant to be and the remedy; the callers decide whether that is fatal
(a sample file, an exported model) or means "rebuild" (a cache, a training checkpoint).

The second job is the run record: ``results/run.json`` must not store this machine's absolute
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
import shlex
import warnings
import zipfile
from pathlib import Path

import h5py
import torch


class CorruptFileError(ValueError):
    """A file exists but cannot be read whole (truncated, garbage, not what it should be).

    The message names the file, what it was meant to be and what to do about it.
    """


# What torch.load raises on a truncated or garbage file: a cut zip archive (RuntimeError from
# its zip reader, or OSError "Invalid argument"), a legacy pickle cut short (EOFError,
# UnpicklingError) or random bytes. PermissionError (an OSError too) is not corruption: it passes.
_TORCH_READ_ERRORS = (RuntimeError, OSError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError,
                      IndexError, KeyError, AttributeError, ImportError, UnicodeDecodeError)


GZIP_MAGIC = b"\x1f\x8b"


def load_torch_file(path, what: str, remedy: str, *, weights_only: bool = False):
    """``torch.load(path)`` on CPU (a gzip-compressed file too), or a clear error naming the file and the remedy.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file should be, for the message (``"training checkpoint"``).
    remedy : str
        What the user should do, for the message (``"delete it and rerun the training"``).
    weights_only : bool
        Passed to ``torch.load`` (the kit's own files hold configs and histories: False).

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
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
                return torch.load(io.BytesIO(f.read()), map_location="cpu", weights_only=weights_only)
        return torch.load(path, map_location="cpu", weights_only=weights_only)
    except PermissionError:
        raise
    except _TORCH_READ_ERRORS as err:
        raise CorruptFileError(f"{what} {path} is truncated or corrupt ({type(err).__name__}: "
                               f"{str(err).splitlines()[0][:160] if str(err) else 'no detail'}); {remedy}") from err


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


@contextlib.contextmanager
def atomic_save(path, suffix: str = ""):
    """Write ``path`` whole or not at all: the one atomic writer of the kit.

    Yields the temporary path (:func:`partial_path`); write the file there. When the block ends
    normally the file is renamed onto ``path`` with ``os.replace`` (atomic on one file system), so
    a reader sees the old file or the new one, never half of one. When the block raises (an error,
    Ctrl-C) the temporary file is removed and ``path`` is left as it was. Parent folders are made.

    Example
    -------
    >>> with atomic_save("results/summary.json") as tmp:      # doctest: +SKIP
    ...     tmp.write_text(json.dumps(summary))
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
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
    caller starts afresh instead of half-using it. Any other error (e.g. a readable file of another
    kind) propagates: that file is not ours to move.
    """
    path = Path(path)
    if not path.exists():
        return None
    try:
        return load(path)
    except CorruptFileError as err:
        try:
            aside = set_aside(path)
        except FileNotFoundError:   # another process of the same run (distributed) moved it first
            aside = path.with_name(path.name + ".corrupt")
        warnings.warn(f"{err}. Set aside as {aside} (nothing deleted); the {what} starts afresh", stacklevel=2)
        return None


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


__all__ = ["CorruptFileError", "load_torch_file", "open_h5", "partial_path", "atomic_save", "leftover_partials",
           "set_aside", "load_or_set_aside", "file_sha256", "portable_path", "portable_record", "portable_command"]
