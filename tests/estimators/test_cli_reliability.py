"""The command line under bad options, broken pipes, memory exhaustion and a first run: one
line, the documented exit code, and no silent minutes."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys

import pytest

from estimators.cli import commands_run, main


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    "argv, text",
    [
        (["run", "example1", "--seed", "-1"], "--seed"),
        (["run", "example1", "--seed", "x"], "--seed"),
        (["run", "example1", "--set", "gain=abc"], "--set gain='abc'"),
        (["run", "example1", "--set", "gain=true"], "gain must be"),
        (["run", "example1", "--set", "residual_filter=abc"], "residual_filter must be"),
        (["run", "example1", "--set", "savgol_order=2.5"], "savgol_order must be an integer"),
        (["run", "example1", "--set", "nosuch=1"], "unknown parameter"),
        (["run", "example1", "--guess", "h=abc"], "--guess h='abc'"),
        (["run", "example1", "--estimator", "nosuch"], "unknown estimator"),
        (["fit", "x.csv", "--model", "example1", "--seed", "-3"], "--seed"),
        (
            ["compare", "example1", "--estimator", "algorithm_a", "--out", "o", "--seeds", "x"],
            "--seeds",
        ),
    ],
)
def test_every_bad_option_is_one_line_naming_it(capsys, argv, text, warm):
    code, out, err = _run_exit(capsys, argv)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and text in lines[0], err


def _run_exit(capsys, argv):
    try:
        return _run(capsys, *argv)
    except SystemExit as exc:  # argparse's errors exit from inside parse_args
        out, err = capsys.readouterr()
        return exc.code, out, err


def test_a_broken_pipe_ends_quietly():
    """``delay-id check example1 | head -1``: the reader goes away, delay-id exits 0 and says
    nothing (no BrokenPipeError)."""
    if shutil.which("head") is None:
        pytest.skip("no head command")
    proc = subprocess.run(
        f"set -o pipefail; '{sys.executable}' -m estimators.cli check example1 | head -1",
        shell=True,
        executable="/bin/bash",
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Error" not in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stdout.strip()


def test_running_out_of_memory_is_one_line(capsys, monkeypatch, warm):
    def exhausted(args):
        raise MemoryError

    monkeypatch.setattr(commands_run, "cmd_check", exhausted)
    code, out, err = _run_exit(capsys, ["check", "example1"])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "out of memory" in err


def test_a_cold_cache_is_announced_and_alive(capsys, monkeypatch):
    """With the kernels not cached, the notice comes before the compile, heartbeat lines while
    it lasts, and the time it took after."""
    from estimators import warmup

    monkeypatch.setattr(warmup, "is_cold", lambda: True)
    monkeypatch.setattr(warmup, "HEARTBEAT", 0.05)
    real = warmup._compile

    def slow():
        import time

        time.sleep(0.2)
        real()

    monkeypatch.setattr(warmup, "_compile", slow)
    code, out, err = _run(capsys, "run", "example1", "--json")
    assert code == 0
    lines = err.strip().splitlines()
    assert lines[0].startswith("compiling the simulation core") and warmup.COLD_COMPILE in lines[0]
    assert any("still compiling" in line for line in lines[1:-1])
    assert lines[-1].startswith("compiled in")


def test_a_warm_cache_says_nothing(capsys, monkeypatch):
    from estimators import warmup

    monkeypatch.setattr(warmup, "is_cold", lambda: False)
    code, out, err = _run(capsys, "run", "example1", "--json")
    assert code == 0 and err == ""


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed")
def test_ray_runs_as_many_cells_at_once_as_asked():
    """A local Ray cluster of `workers` CPUs, bound to 127.0.0.1: at most that many cells in
    flight, and that many at some point."""
    import ray

    from estimators.compare import _run_ray, build_cells, start_local_ray

    cells = build_cells(
        ["example1"],
        [("algorithm_a", {}), ("algorithm_b", {}), ("algorithm_c", {}), ("gradient", {})],
        2,
    )

    def most_in_flight(results) -> int:
        spans = sorted(r["span"] for r in results)
        events = sorted([(a, 1) for a, _ in spans] + [(b, -1) for _, b in spans])
        in_flight, most = 0, 0
        for _, step in events:
            in_flight += step
            most = max(most, in_flight)
        return most

    start_local_ray(2)
    try:
        assert ray.cluster_resources()["CPU"] == 2
        assert {node["NodeManagerAddress"] for node in ray.nodes()} == {"127.0.0.1"}
        for workers in (2, 1):
            assert most_in_flight(_run_ray(cells, "local", None, workers)) == workers
    finally:
        ray.shutdown()


@pytest.fixture
def full_disk(tmp_path):
    """A 64 KiB tmpfs: far too small for an episode's logs."""
    from disks import small_tmpfs

    with small_tmpfs(tmp_path / "full") as mount_point:
        yield mount_point


@pytest.fixture
def warm(monkeypatch):
    """No compile notice (the kernels are compiled by the first test that needs them)."""
    from estimators import warmup

    monkeypatch.setattr(warmup, "is_cold", lambda: False)


def test_a_full_disk_keeps_the_result(full_disk, capsys, warm):
    """``delay-id run example1 --json --log-dir FULL``: the estimate is printed; each log file
    that could not be written is one line after it; exit code 1."""
    import json

    code, out, err = _run(capsys, "run", "example1", "--json", "--log-dir", full_disk)
    assert code == 1
    result = json.loads(out)
    assert abs(result["estimate"][0] - 1.0) < 1e-6
    lines = err.strip().splitlines()
    assert lines and all(line.startswith("delay-id run: cannot write ") for line in lines), err
    assert all("No space left on device" in line for line in lines)
    assert result["log_errors"] == [line.removeprefix("delay-id run: ") for line in lines]
    # the human summary too
    code, out, err = _run(capsys, "run", "example1", "--log-dir", full_disk)
    assert code == 1 and "estimate" in out and "cannot write" in err


def test_a_write_error_in_fit_and_compare_keeps_the_results(tmp_path, capsys, monkeypatch, warm):
    """An injected ENOSPC on every .mcap file: fit and compare print their results, name each
    failed file in one line, and exit 1."""
    import errno
    import json

    from logging_tools import mcap_writer

    original = mcap_writer.McapEpisodeWriter.__init__

    def failing(self, stream, *args, **kwargs):
        class Full:
            def write(self, data):
                raise OSError(errno.ENOSPC, "No space left on device")

            def __getattr__(self, name):
                return getattr(stream, name)

        original(self, Full(), *args, **kwargs)

    monkeypatch.setattr(mcap_writer.McapEpisodeWriter, "__init__", failing)
    from recorded_cases import CASES

    case = CASES["fopdt_delay"]
    model = case.write_model(tmp_path / "model.toml")
    data = case.write_csv(tmp_path / "run.csv", ts=0.1)
    code, out, err = _run(
        capsys, "fit", data, "--model", model, "--json", "--log-dir", tmp_path / "logs"
    )
    assert code == 1, err
    assert json.loads(out)["estimate"]
    assert "cannot write" in err and ".mcap" in err and len(err.strip().splitlines()) == 1
    code, out, err = _run(
        capsys,
        "compare",
        "example1",
        "--estimator",
        "algorithm_a",
        "--seeds",
        2,
        "--out",
        tmp_path / "cmp",
        "--log-dir",
        tmp_path / "cl",
    )
    assert code == 1
    assert "algorithm_a" in out and (tmp_path / "cmp" / "results.csv").is_file()
    assert "cannot write" in err and ".mcap" in err


def test_a_scenario_warning_is_one_line_on_stderr(capsys, tmp_path):
    """`delay-id` shows a ScenarioWarning as one ``warning:`` line, not Python's two-line form
    (the command imports delay_env only once it runs, after the display is set up)."""
    import warnings

    text = (
        'name = "short"\ndt = 0.01\nduration = 1.0\n[params]\nh = 0.0005\n'
        '[[terms]]\ndelay = 0.0\nA = [[-1.0]]\n[[terms]]\ndelay = "h"\nA = [[0.5]]\n'
        "[unknown]\nh = { min = 0.0, max = 2.0 }\n"
    )
    path = tmp_path / "short.toml"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        code, _, err = _run(capsys, "check", path, "--json")
    assert code == 0
    shown = [line for line in err.splitlines() if "shorter than dt" in line]
    assert len(shown) == 1 and shown[0].startswith("warning: ") and "params.h" in shown[0]
