"""The command line: exit codes and one-line errors."""

import subprocess
import sys

from shadowcarve.cli import main

from .conftest import SCENES


def test_synth_writes_a_dataset(tmp_path, capsys):
    out = tmp_path / "cuboid"
    assert main(["synth", str(SCENES / "cuboid.xml"), "--out", str(out), "--views", "3",
                 "--resolution", "20"]) == 0
    assert "3 cameras x 1 light(s) = 3 frames at 20x20" in capsys.readouterr().out
    assert (out / "transforms.json").is_file() and len(list((out / "masks").iterdir())) == 3


def test_bad_scene_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["synth", str(tmp_path / "nope.xml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("shadowcarve: error:") and err.count("\n") == 1


def test_an_error_naming_a_control_character_stays_one_line(tmp_path, capsys):
    """A path with a record separator or a newline in it (a fuzzed transforms.json) is
    written escaped, so the error is still one line."""
    assert main(["synth", str(tmp_path / "a\x1eb\nc.xml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err.splitlines()) == 1 and "a\\x1eb\\nc" in err


def test_console_script_runs_as_a_module():
    done = subprocess.run([sys.executable, "-m", "shadowcarve", "--version"],
                          capture_output=True, text=True, check=True)
    assert done.stdout.startswith("shadowcarve ")


def test_inspect_draws_the_dataset(tmp_path, capsys):
    data = tmp_path / "cuboid"
    assert main(["synth", str(SCENES / "cuboid.xml"), "--out", str(data), "--views", "4",
                 "--resolution", "16"]) == 0
    assert main(["inspect", str(data), "--out", str(tmp_path / "look.png")]) == 0
    out = capsys.readouterr().out
    assert "4 frames, 4 cameras" in out and "light 0: point" in out
    assert (tmp_path / "look.png").stat().st_size > 1000
