"""The committed pack of the unfinished official-length study (``--pack-cells``): it belongs to the
default study at ``--epoch-scale 1.0``, it holds every cell of the bundled official-length file (so
resuming from the pack alone loses nothing), and the README's count of it is the file's."""
import json
import re

from openess_lite.experiments import report as R
from openess_lite.experiments import study as S

from bench_modules import ROOT, squash

ANNOTATION_EFFICIENT = ROOT / "data" / "annotation_efficient"
PACK = ANNOTATION_EFFICIENT / "efficient_scale1_cells.json"
LONG_FILE = ANNOTATION_EFFICIENT / "efficient_scale1_voxel.json"


def default_keys(cfg: S.EfficientConfig) -> set:
    """Every cell key of ``cfg``'s study, its schedule-selection runs included."""
    fractions = [f"{f:g}" for f in cfg.budgets] + (["full"] if cfg.full else [])
    select = {S.selection_key(cfg.settings[0], i, p, lr, cfg.seeds[0])
              for p in fractions for lr in cfg.lr_grid for i in S.SELECTION_INITS}
    return {S.cell_key(*c) for c in S.study_cells(cfg)} | select


def test_pack_is_part_of_the_default_study_at_the_official_length():
    pack = json.loads(PACK.read_text())
    long = R.load_efficient(LONG_FILE)
    assert pack["format"] == S.PACK_FORMAT
    assert pack["identities"] == [long["config"]["table3"]["identity"]]
    assert {r["identity"] for r in pack["cells"]} == set(pack["identities"])
    keys = [r["key"] for r in pack["cells"]]
    assert len(keys) == len(set(keys))
    assert set(keys) <= default_keys(S.EfficientConfig(epoch_scale=1.0))


def test_pack_holds_every_cell_of_the_bundled_official_length_file():
    by_key = {r["key"]: r for r in json.loads(PACK.read_text())["cells"]}
    long = R.load_efficient(LONG_FILE)
    bundled = list(long["cells"]) + [r for s in long["schedules"].values() for per in s["grid"].values()
                                     for r in per.values()]
    for rec in bundled:
        packed = by_key[rec["key"]]
        assert abs(packed["miou"] - rec["miou"]) <= 5e-5 and packed.get("steps_run") == rec.get("steps_run")


def test_readme_counts_the_pack():
    pack = json.loads(PACK.read_text())
    n_main = sum(not r["key"].startswith("select/") for r in pack["cells"])
    total = len(S.study_cells(S.EfficientConfig(epoch_scale=1.0)))
    readme = squash((ROOT / "README.md").read_text())
    assert squash(f"`data/annotation_efficient/efficient_scale1_cells.json` holds {n_main} of its {total} cells") \
        in readme, re.findall(r"efficient_scale1_cells\.json` holds \d+", readme)
