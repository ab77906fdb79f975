"""The eraser-model comparison: one playback per eraser model, statistics and the figure."""

import json

import pytest

from vfil.cli import main
from vfil.eval.contact_figure import contact_comparison, plot_contact_comparison
from vfil.eval.trial import TrialConfig


@pytest.fixture(scope="module")
def demos(one_demo_dataset):
    return one_demo_dataset(14.0, 5)


def test_the_felt_eraser_stays_loaded_where_the_box_flickers(demos, tmp_path):
    runs = contact_comparison(demos, 0.10, 1.4, seed=1, config=TrialConfig(duration_s=10.0))
    by_model = {r.eraser_contact: r for r in runs}
    assert set(by_model) == {"box", "felt"}
    felt, box = by_model["felt"].stats, by_model["box"].stats
    assert felt["no_contact_samples"] == 0
    assert felt["force_p5_n"] > 1.0  # pressed all the time
    assert box["no_contact_samples"] > 0 and box["force_p5_n"] < felt["force_p5_n"]
    png = plot_contact_comparison(runs, tmp_path / "c.png")
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_eraser_contact_command_writes_figure_and_summary(demos, tmp_path, capsys):
    assert main(["eraser-contact", "--data", str(demos), "--out", str(tmp_path / "e")]) == 0
    summary = json.loads((tmp_path / "e" / "eraser_contact.json").read_text())
    assert [r["eraser_contact"] for r in summary["runs"]] == ["box", "felt"]
    assert "vfil eraser-contact --data" in summary["command"]
    assert (tmp_path / "e" / "eraser_contact.png").is_file()


def test_eraser_contact_command_refuses_a_missing_dataset(tmp_path, capsys):
    assert main(["eraser-contact", "--data", str(tmp_path), "--out", str(tmp_path / "e")]) == 2
    assert "no dataset here" in capsys.readouterr().err
