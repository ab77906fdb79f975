"""`vfil bilateral-demo`: the command writes its picture and summary; bad options are refused."""

import json

import pytest

from vfil.cli import main


def test_bilateral_demo_writes_png_and_summary(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["bilateral-demo", "--out", str(out), "--duration", "6", "--seed", "2"]) == 0
    png = out / "bilateral_demo.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "bilateral_demo.json").read_text())
    assert summary["seed"] == 2
    assert max(summary["rms_sync_error_rad"].values()) < 0.01
    assert summary["final_fingertip_height_follower_m"] == pytest.approx(0.10, abs=3e-3)
    assert not list(out.glob(".*tmp*"))  # the atomic write left no temporary behind
    assert json.loads(capsys.readouterr().out)["png"] == str(png)


def test_bilateral_demo_refuses_a_non_positive_duration(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bilateral-demo", "--out", str(tmp_path), "--duration", "-1"])
    assert exc.value.code == 2
    assert "must be a finite number > 0" in capsys.readouterr().err


def test_help_lists_the_demo(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "bilateral-demo" in capsys.readouterr().out


def test_bilateral_demo_refuses_a_duration_that_ends_before_the_press(tmp_path, capsys):
    assert main(["bilateral-demo", "--out", str(tmp_path), "--duration", "3"]) == 2
    assert "too short" in capsys.readouterr().err


def test_bad_options_leave_nothing_behind(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["bilateral-demo", "--out", str(out), "--duration", "3"]) == 2
    assert not out.exists()
    with pytest.raises(SystemExit):
        main(["collect", "--out", str(tmp_path / "c"), "--workers", "0"])
    assert "at least 1 worker" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert (
        main(
            [
                "collect",
                "--out",
                str(blocker / "sub"),
                "--repeats",
                "1",
                "--frequencies",
                "0.6",
                "--heights-cm",
                "10",
                "--quiet",
            ]
        )
        == 2
    )
    assert "vfil collect: error:" in capsys.readouterr().err
