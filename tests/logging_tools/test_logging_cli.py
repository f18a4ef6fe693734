"""The ``delay-logs`` command line, including bad input (exit code 2, one line)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from logging_toy_envs import REPOSITORY_ROOT, ToyDelayEnv, run_logged_episode

from logging_tools import EpisodeLogger, read_episode
from logging_tools.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    directory = tmp_path_factory.mktemp("cli")
    env = EpisodeLogger(
        ToyDelayEnv(episode_steps=30), directory, estimator="algorithm_a", flush_every=8
    )
    run_logged_episode(env, seed=4)
    env.close()
    return {path.suffix: path for path in env.files}


def test_info(files, capsys):
    assert main(["info", str(files[".mcap"])]) == 0
    out = capsys.readouterr().out
    assert "steps: 30" in out and "info/truth  (2,)" in out and '"algorithm_a"' in out
    assert main(["info", "--json", str(files[".rrd"])]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 30 and summary["complete"] and summary["format"] == "rrd"
    assert summary["series"]["obs/x"] == [2] and summary["meta"]["seed"] == 4
    assert summary["end_time"] == pytest.approx(0.30)


def test_verify(files, capsys, tmp_path):
    assert main(["verify", str(files[".rrd"]), str(files[".mcap"])]) == 0
    assert capsys.readouterr().out.count("ok ") == 2
    env = EpisodeLogger(ToyDelayEnv(episode_steps=100), tmp_path, formats=("mcap",), flush_every=8)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(2))
    assert main(["verify", str(env.files[0])]) == 1
    assert "unfinished" in capsys.readouterr().out
    env.close()


@pytest.mark.parametrize("source_suffix", [".mcap", ".rrd"])
def test_convert_round_trip(files, tmp_path, source_suffix, capsys):
    target = tmp_path / ("converted.rrd" if source_suffix == ".mcap" else "converted.mcap")
    assert main(["convert", str(files[source_suffix]), "-o", str(target)]) == 0
    assert "30 steps" in capsys.readouterr().out
    original, converted = read_episode(files[source_suffix]), read_episode(target)
    np.testing.assert_array_equal(original.time, converted.time)
    for name, values in original.data.items():
        np.testing.assert_array_equal(converted.data[name], values)
    assert converted.meta == original.meta
    assert main(["convert", str(files[source_suffix]), "-o", str(target)]) == 2  # exists
    assert "already exists" in capsys.readouterr().err


def test_view_dry_run_serves_the_web_viewer_without_a_display(files, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", "--dry-run", str(files[".rrd"]), str(files[".mcap"])]) == 0
    command = capsys.readouterr().out.strip()
    assert "rerun" in command and str(files[".rrd"]) in command and command.endswith("--web-viewer")
    monkeypatch.setenv("DISPLAY", ":0")
    assert main(["view", "--dry-run", str(files[".rrd"])]) == 0
    assert "--web-viewer" not in capsys.readouterr().out


def test_recover_of_a_finished_file_writes_nothing(files, capsys):
    assert main(["recover", str(files[".mcap"])]) == 0
    assert "already finished" in capsys.readouterr().out
    assert not files[".mcap"].with_name(files[".mcap"].stem + ".recovered.mcap").exists()


@pytest.mark.parametrize("command", ["info", "verify", "convert", "view", "recover"])
def test_bad_input_exits_2_with_one_line(command, tmp_path, capsys):
    # verify reports each file on a line of its own, a FAILED one with exit code 1
    code, stream = (1, "out") if command == "verify" else (2, "err")
    missing = tmp_path / "missing.rrd"
    assert main([command, str(missing)]) == code
    err = getattr(capsys.readouterr(), stream)
    assert err.count("\n") == 1 and str(missing) in err
    not_a_log = tmp_path / "notes.mcap"
    not_a_log.write_text("hello")
    assert main([command, str(not_a_log)]) == code
    err = getattr(capsys.readouterr(), stream)
    assert err.count("\n") == 1 and str(not_a_log) in err and "not" in err


def test_convert_into_an_unwritable_place_exits_2(files, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    target = blocker / "out.rrd"
    assert main(["convert", str(files[".mcap"]), "-o", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(target) in err


def test_unknown_command_exits_2(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["frobnicate"])
    assert exit_info.value.code == 2


def test_module_entry_point(files):
    result = subprocess.run(
        [sys.executable, "-m", "logging_tools.cli", "info", str(files[".rrd"])],
        capture_output=True,
        text=True,
        cwd=REPOSITORY_ROOT,
        timeout=120,
    )
    assert result.returncode == 0 and "steps: 30" in result.stdout
