"""Scene files that are not scene files: refused in one line before they are read whole
(issue 21 #12: `fibrejax run /dev/zero` read until the machine ran out of memory; 5,000
nested arrays raised a RecursionError traceback)."""
import os

import pytest

from fibrejax.cli import main
from fibrejax.config.tomlfile import MAX_CONFIG_BYTES


def _one_line(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("fibrejax: config error: config:"), err
    for n in needles:
        assert n in err, err


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero here")
def test_an_endless_file_is_refused_after_a_mebibyte(tmp_path, capsys):
    assert main(["run", "/dev/zero", "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "/dev/zero", "larger than 1024 KiB")
    assert not (tmp_path / "o").exists()


def test_a_file_just_over_the_limit_is_refused_and_one_under_it_is_read(tmp_path, capsys):
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * MAX_CONFIG_BYTES + "\n")
    assert main(["run", str(big), "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "larger than")
    # a comment-only file under the limit is read (and then runs the defaults' checks)
    small = tmp_path / "small.toml"
    small.write_text("# a comment\n[scene]\nname = 123\n")
    assert main(["run", str(small), "--out", str(tmp_path / "o")]) == 2
    assert "scene.name" in capsys.readouterr().err          # read, then validated


def test_deep_nesting_is_refused_in_one_line(tmp_path, capsys):
    deep = tmp_path / "deep.toml"
    deep.write_text("[scene]\nname = " + "[" * 5000 + "]" * 5000 + "\n")
    assert main(["run", str(deep), "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys, "nests tables or arrays too deeply")


def test_a_voidage_exponent_beyond_any_bed_is_refused(tmp_path, capsys):
    # issue 21 #13: chi0 = 200 ran and stopped with exit 3 blaming the time step;
    # eps^-chi0 at a packed bed's eps = 0.4 is 4e79 there, below 1e4 at the bound of 10
    quick = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                         "configs", "quickstart.toml")
    assert main(["run", quick, "--set", "drag.constants.chi0=200",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "drag.constants.chi0" in err and "[0, 10]" in err
    assert not (tmp_path / "o").exists()
    assert 0.4 ** -10.0 < 1e4
