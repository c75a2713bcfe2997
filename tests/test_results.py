"""The results page of tools/results.py: built from a folder of models, with its tables, figures
and the claims it can check."""
import json
import sys

import pytest

from conftest import SMALL_FACES, random_model
from pandas_nb.checkpoint import save_checkpoint
from pandas_nb.config import NJFConfig
from pandas_nb.dataset import load_dataset
from pandas_nb.evaluate import EvalSettings
from pandas_nb.nn.njf import NJF


@pytest.fixture(scope="module")
def hand_data(tmp_path_factory):
    """A small data_synth hand: 16 poses (2 test), 5 frames per motion, partial poses, one scan, a
    held-out identity, a remeshed variant."""
    from data_synth.dataset import make_dataset

    out = tmp_path_factory.mktemp("hand") / "data"
    make_dataset("hand", 16, 0, str(out), faces=SMALL_FACES["hand"], frames=5, n_scans=1, n_partial_targets=1,
                 holdout_identities=1, holdout_poses=2, remeshed_faces=[1200], progress=False)
    return load_dataset(out)


@pytest.mark.slow
def test_results_page_from_the_models_in_a_folder(hand_data, tmp_path):
    """The results command on a folder holding a family's model and one companion, with the
    evaluation dataset already in place: tables, figures, the claims it can check."""
    import shutil

    from tools.results import build, dataset_command, families

    ck = tmp_path / "ck"
    save_checkpoint(ck / "hand.pt", random_model(3, std=0.05))
    save_checkpoint(ck / "njf_hand.pt", NJF(NJFConfig.preset("tiny")))
    (ck / "hand_odd.pt").write_bytes(b"")                 # not a companion name: listed as a family
    assert families(ck) == ["hand", "hand_odd"]
    (ck / "hand_odd.pt").unlink()
    work = tmp_path / "work"
    shutil.copytree(hand_data.path, work / "hand-eval")
    cmd = dataset_command("hand", work / "hand-eval")
    assert cmd[cmd.index("--n") + 1] == "120" and cmd[cmd.index("--remeshed-faces") + 1] == "2000"
    assert cmd[cmd.index("--holdout-identities") + 1] == "2"
    assert "--rigid" not in cmd   # the default (soft-tissue) family, the data the shipped models learned
    with pytest.raises(ValueError, match="no evaluation dataset"):
        dataset_command("my_meshes", work / "x", ck)
    (ck / "metrics.json").write_text(json.dumps({"my_meshes": {"dataset_command": "python -m my_tool --out DIR"}}))
    assert dataset_command("my_meshes", work / "x", ck) == [sys.executable, "-m", "my_tool", "--out", str(work / "x")]
    (ck / "metrics.json").unlink()
    page = build(tmp_path / "docs" / "results.md", ck, work=work, progress=False,
                 settings=EvalSettings(n_samples=300, arap_iters=5, arap_steps=2, max_items=2))
    text = page.read_text()
    for section in ("## Headline: correspondence-free track", "## Headline: oracle track", "## scan_reconstruction",
                    "## scan_interpolation", "## scan_local", "## reconstruction (oracle)", "## interpolation",
                    "## local_binary", "## local (oracle)", "## scan (oracle)", "## remesh_code",
                    "## Exact by construction", "## Where PaNDaS loses", "## The paper's claims",
                    "## Known limitations"):
        assert section in text
    assert "`njf` njf_hand.pt" in text and "| `arap` |" in text
    # the default hand has soft tissue and staggered joints: no oracle row of it is exact by construction
    assert "| `jacobian_interp` | " in text and "`jacobian_interp` (exact by construction" not in text
    claims = [line for line in text.splitlines() if line.startswith("| holistic interpolation toward a scan")]
    verdicts = ("**holds**", "**tie**", "**fails**")
    cells = [[c.strip() for c in line.strip().strip("|").split("|")] for line in claims]
    assert claims and all(c[5] in verdicts and c[7] in verdicts and c[8].endswith(" of " + c[2].split("n = ")[1]) for c in cells)
    assert "training identities | held-out identities" in text
    figures = sorted(p.name for p in (tmp_path / "docs" / "results").glob("*.png"))
    assert figures == sorted(f"hand_{e}.png" for e in ("reconstruction", "interpolation", "local", "scan", "remesh_code",
                                                        "scan_local"))
    from tools.results import rebuild_page

    again = rebuild_page(page, ck, work=work).read_text()          # from the saved records, no evaluation
    def tables(page_text):       # every table row but the settings row (its evaluation time is rounded)
        return [line for line in page_text.splitlines() if line.startswith("| ") and "`python -m data_synth" not in line]

    assert tables(again) == tables(text) and len(tables(text)) > 50
    doc = json.loads((tmp_path / "docs" / "results" / "hand.json").read_text())
    assert {r["method"] for r in doc["results"]} >= {"pandas", "njf", "linear"}

    # one experiment evaluated again and put in place of its saved records; the others untouched
    from tools.results import merge_records

    build(page, ck, work=work, progress=False, experiments=["scan_reconstruction"],
          settings=EvalSettings(n_samples=300, arap_iters=5, arap_steps=2, max_items=2))
    merged = json.loads((tmp_path / "docs" / "results" / "hand.json").read_text())
    assert set(merged["settings"]["rerun"]) == {"scan_reconstruction"}
    assert [r for r in merged["results"] if r["experiment"] != "scan_reconstruction"] == [
        r for r in doc["results"] if r["experiment"] != "scan_reconstruction"]
    for m, it in doc["items"]["scan_reconstruction"].items():       # same models and data: same values
        assert merged["items"]["scan_reconstruction"][m]["subset"] == it["subset"]
        for k, v in it.items():
            if k != "subset":
                assert merged["items"]["scan_reconstruction"][m][k] == pytest.approx(v, rel=1e-4, abs=1e-7)
    assert "`scan_reconstruction` evaluated again on" in page.read_text()
    other = json.loads(json.dumps(doc))
    other["settings"]["checkpoints"]["pandas"]["step"] += 1
    with pytest.raises(ValueError, match="checkpoint of 'pandas' differ"):
        merge_records(other, doc, ["scan_reconstruction"], "2026-01-01")
    other = json.loads(json.dumps(doc))
    other["settings"]["evaluation"]["n_samples"] = 301
    with pytest.raises(ValueError, match="evaluation settings differ"):
        merge_records(other, doc, ["scan_reconstruction"], "2026-01-01")


def test_seed_spread_sentence_follows_the_table(tmp_path):
    """The results page's sentence on training seeds is computed from the checkpoint table: the
    values, their range, the untrained seeds, and the ordering claim only when the ranges do not overlap."""
    from tools import results

    def table(values):
        doc = {n: {"test": {"rms_over_diag_mean": v / 100}} for n, v in values.items()}
        (tmp_path / "metrics.json").write_text(json.dumps(doc))
        return results.seed_spread(tmp_path)

    apart = table({"hand": 1.0, "hand_seed1": 1.1, "hand_seed2": 1.2,
                   "njf_hand": 1.4, "njf_hand_seed1": 1.5, "njf_hand_seed2": 1.6})
    assert "`pandas` 1.00% / 1.10% / 1.20% (range 0.20 points)" in apart
    assert "Every PaNDaS seed is below every NJF-style seed" in apart
    overlap = table({"hand": 1.0, "hand_seed1": 1.5, "hand_seed2": 1.2,
                     "njf_hand": 1.4, "njf_hand_seed1": 1.5, "njf_hand_seed2": 1.6})
    assert "overlap" in overlap and "Every PaNDaS" not in overlap
    assert "no checkpoint table records other seeds" in results.seed_spread(tmp_path / "empty")
    one = table({"hand": 1.0, "njf_hand": 1.4, "njf_hand_seed1": 1.5})
    assert "2 of its seeds not trained" in one and "1 of its seeds not trained" in one
    assert "Every PaNDaS" not in one and "overlap" not in one


def test_cd_note_names_where_doing_nothing_scores_lower():
    from pandas_nb.evaluate import Evaluation
    from tools.results import cd_below_doing_nothing

    def ev(identity_cd):
        rec = [{"method": m, "experiment": "scan", "metric": k, "value": v} for m, k, v in (
            ("identity", "chamfer_as_solved", identity_cd), ("pandas", "chamfer_as_solved", 0.001),
            ("identity", "rms_over_diag_as_solved", 0.007), ("pandas", "rms_over_diag_as_solved", 0.003))]
        return {"face": Evaluation(rec, [], {}, {}, {}, {}, {})}

    note = cd_below_doing_nothing(ev(0.0006))
    assert len(note) == 1 and "face `scan` (doing nothing: as solved 0.06% against PaNDaS's 0.10%" in note[0]
    assert "no higher one with the translation removed" in note[0]     # no translation-removed CD: not placement
    assert "RMS/diag as solved 0.70% against 0.30%" in note[0]
    assert cd_below_doing_nothing(ev(0.002)) == []


def test_paired_difference_is_item_by_item():
    from pandas_nb.evaluate import Evaluation
    from tools.results import bootstrap_interval, paired_differences, paired_verdict

    # the other method is worse by 0.1 on every item, while the items spread far more than that
    ours = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    items = {"x": {"pandas": {"subset": ["a"] * 6, "m": ours}, "njf": {"subset": ["a"] * 6, "m": [v + 0.1 for v in ours]},
                   "odd": {"subset": ["b"] * 6, "m": ours}}}
    ev = Evaluation([], [], {}, {}, {}, {}, items)
    d = paired_differences(ev, "x", "pandas", "njf", "m")
    assert d == pytest.approx([-0.1] * 6)
    assert paired_verdict(bootstrap_interval(d)) == "holds"
    a, b = bootstrap_interval(ours), bootstrap_interval(items["x"]["njf"]["m"])
    assert a[2] > b[1]                                  # the unpaired intervals overlap: a tie by that rule
    assert paired_differences(ev, "x", "pandas", "njf", "m", subset=lambda s: s == "z") == []
    with pytest.raises(ValueError, match="different items"):
        paired_differences(ev, "x", "pandas", "odd", "m")


def test_free_track_standing_names_the_methods_pandas_is_not_ahead_of():
    from pandas_nb.evaluate import Evaluation
    from tools.results import free_track_standing

    ours = [0.01, 0.02, 0.03, 0.04, 0.05, 0.06]
    metric = "rms_over_diag_as_solved"
    items = {"scan_local": {"pandas": {"subset": ["a"] * 6, metric: ours},
                            "njf": {"subset": ["a"] * 6, metric: [v + 0.001 for v in ours]},
                            "arap": {"subset": ["a"] * 6, metric: [v - 0.002 for v in ours]},
                            "identity": {"subset": ["a"] * 6, metric: [v - 0.01 for v in ours]}}}
    lines = free_track_standing({"hand": Evaluation([], [], {}, {}, {}, {}, items)})
    line = next(x for x in lines if x.startswith("- hand, scan_local"))
    assert "`arap` (fails: +0.20%" in line and "`njf`" not in line and "identity" not in line
    items["scan_local"].pop("arap")
    lines = free_track_standing({"hand": Evaluation([], [], {}, {}, {}, {}, items)})
    assert any("below 0 against every one" in x for x in lines)
