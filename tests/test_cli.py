"""The psm command: output of each subcommand, clean errors with exit status 2."""

from __future__ import annotations

import pytest

from psm.cli import main


def test_adjust_prints_the_coarse_displacements(capsys):
    assert main(["adjust", "--rpy", "8.5", "0", "0"]) == 0
    out = capsys.readouterr().out
    assert "coarse leg 1 (c1): d =" in out and "coarse leg 3 (c3)" in out
    assert "fine residual" in out


def test_adjust_outside_the_workspace_is_a_clean_error(capsys):
    assert main(["adjust", "--rpy", "0", "0", "30"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("psm adjust: error: coarse leg")
    assert "beyond its stroke end" in err and "Traceback" not in err


def test_workspace_prints_the_limits(capsys):
    assert main(["workspace"]) == 0
    out = capsys.readouterr().out
    assert "roll" in out and "paper Table 1" in out


def test_malformed_design_is_a_clean_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[design]\nname = 'x'\n", encoding="utf-8")
    assert main(["workspace", "--design", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "geometry" in err and "required field is missing" in err


def test_urdf_writes_the_shipped_files(tmp_path, capsys):
    assert main(["urdf", "--out", str(tmp_path)]) == 0
    assert {p.name for p in tmp_path.iterdir()} == {
        "psm_reference.urdf",
        "psm_reference_lsm.urdf",
        "psm_ideal.urdf",
        "psm_mirror.urdf",
        "psm_mirror_lsm.urdf",
    }


def test_unknown_only_prefix(tmp_path, capsys):
    assert main(["validate", "--quick", "--out", str(tmp_path), "--only", "nope."]) == 2
    assert "matches no claim id" in capsys.readouterr().err


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for cmd in ("validate", "urdf", "adjust", "workspace", "calibrate"):
        assert cmd in out


@pytest.mark.parametrize(
    ("rpy", "words"),
    [
        (["nan", "0", "0"], "roll = nan"),
        (["0", "inf", "0"], "pitch = inf"),
        (["1e308", "0", "0"], "beyond the limit +-180 deg"),
        (["0", "0", "-181"], "yaw = '-181 deg'"),
    ],
)
def test_adjust_refuses_non_finite_and_out_of_range_angles(capsys, rpy, words):
    assert main(["adjust", "--rpy", *rpy]) == 2
    err = capsys.readouterr().err
    assert err.startswith("psm adjust: error:") and words in err and "Traceback" not in err
