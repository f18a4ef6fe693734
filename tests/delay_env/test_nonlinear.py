"""Nonlinear right-hand sides (``rhs``, model (23)): the generated code against the linear core.

A linear plant written as an ``rhs`` expression runs through the generated code and the
nonlinear lookups; written as ``[[terms]]`` it runs through the interpreted linear core. The
two are independent paths through the integrator: equal trajectories and sensitivities (to
rounding) show that the generated part takes the same delayed values, sides at discontinuities
(Example 1's jump at 0, seen at t = h) and derivatives. The accuracy against an independent
solver is `test_nonlinear_accuracy.py`.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import delay_env  # noqa: F401  (registers the envs)
from delay_env import ScenarioError, load_scenario
from delay_env.compiled_rhs import CACHE_ENV, compile_structure
from delay_env.plant import simulate
from delay_env.scenario_writer import scenario_to_dict

EXAMPLE1_RHS = {
    "name": "example1_rhs",
    "dt": 0.001,
    "duration": 3.0,
    "params": {"a0": -0.5, "a1": 1.0, "h": 1.0},
    "rhs": ["a0 * x0 + a1 * x0(t - h)"],
    "initial": {"past": [0.0], "x0": [1.0]},
    "unknown": {"h": {"guess": 0.8, "min": 0.0, "max": 2.0}},
}


def linear(name: str, duration: float):
    sc = scenario_to_dict(load_scenario(name))
    sc["duration"] = duration
    return sc


def written_as_rhs(d: dict, rhs: list[str]) -> dict:
    """`d` with its terms replaced by `rhs`."""
    out = copy.deepcopy(d)
    out.pop("terms")
    out["name"] = d["name"] + "_rhs"
    out["rhs"] = rhs
    return out


def assert_same_trajectory(a: dict, b: dict, seed: int = 0, atol: float = 1e-13):
    ta = simulate(load_scenario(a), seed=seed)
    tb = simulate(load_scenario(b), seed=seed)
    np.testing.assert_allclose(ta.x, tb.x, rtol=0, atol=atol)
    np.testing.assert_allclose(ta.xdot, tb.xdot, rtol=0, atol=atol * 10)
    steps = np.arange(0, ta.t.size, 97)
    for theta in (ta.truth[0], 0.9 * ta.truth[0]):
        fa, ja = ta.rhs(theta, steps)
        fb, jb = tb.rhs(theta, steps)
        np.testing.assert_allclose(fa, fb, rtol=0, atol=atol * 10)
        np.testing.assert_allclose(ja, jb, rtol=0, atol=atol * 100)
    return ta, tb


def test_example1_as_rhs_equals_the_linear_core():
    """The jump of x at 0 reaches x(t - h) at t = h = 1 on the grid: the sides must agree."""
    assert_same_trajectory(linear("example1", 3.0), EXAMPLE1_RHS)


def test_rhs_added_to_terms_equals_all_terms():
    mixed = copy.deepcopy(EXAMPLE1_RHS)
    mixed["terms"] = [{"delay": 0.0, "A": [["a0"]]}]
    mixed["rhs"] = ["a1 * x0(t - h)"]
    assert_same_trajectory(linear("example1", 3.0), mixed)


def test_example2_input_delay_as_rhs_equals_the_linear_core():
    d = linear("example2", 12.0)
    assert_same_trajectory(d, written_as_rhs(d, ["a * x0(t - h1) + b * u0(t - h2)"]), seed=3)


def test_example3_two_states_as_rhs_equals_the_linear_core():
    d = linear("example3", 4.0)
    rhs = ["a * x0 + x1(t - h)", "a * x1 - x0(t - h)"]
    assert_same_trajectory(d, written_as_rhs(d, rhs))


def test_time_varying_delay_expression_equals_a_sine_parameter():
    base = {
        "name": "varying",
        "dt": 0.001,
        "duration": 4.0,
        "initial": {"past": [1.0], "x0": [1.0]},
    }
    as_param = dict(
        base,
        params={"a": -1.0, "h": {"mean": 1.0, "amplitude": 0.2, "omega": 2.0, "phase": 0.3}},
        terms=[{"delay": "h", "A": [["a"]]}],
    )
    as_expression = dict(base, params={"a": -1.0}, rhs=["a * x0(t - (1 + 0.2 * sin(2 * t + 0.3)))"])
    ta, tb = (simulate(load_scenario(d)) for d in (as_param, as_expression))
    np.testing.assert_allclose(ta.x, tb.x, rtol=0, atol=1e-13)
    assert load_scenario(as_expression).h_max == pytest.approx(1.2, abs=1e-6)


def test_vector_env_sub_envs_equal_single_envs():
    seeds = [4, 5, 6]
    venv = gym.make_vec("delay_env/DelayID-v0", num_envs=3, scenario="saturation")
    obs, _ = venv.reset(seed=seeds)
    singles = [gym.make("delay_env/DelayID-v0", scenario="saturation") for _ in seeds]
    for env, s in zip(singles, seeds, strict=True):
        env.reset(seed=s)
    action = np.array([1.7, 0.45])
    for _ in range(300):
        obs, _, _, _, info = venv.step(np.tile(action, (3, 1)))
        for i, env in enumerate(singles):
            o, _, _, _, inf = env.step(action)
            np.testing.assert_array_equal(obs["x"][i], o["x"])
            np.testing.assert_array_equal(obs["xdot"][i], o["xdot"])
            np.testing.assert_array_equal(info["residual"][i], inf["residual"])


def test_residual_at_the_truth_is_rounding_and_the_env_reports_it():
    env = gym.make("delay_env/DelayID-v0", scenario="hutchinson")
    env.reset(seed=0)
    for _ in range(3000):
        _, _, _, _, info = env.step(np.array([1.0, 2.0]))
        assert np.abs(info["residual"]).max() < 1e-9
    _, _, _, _, info = env.step(np.array([0.8, 2.0]))
    assert np.abs(info["residual"]).max() > 1e-3


@pytest.mark.parametrize(
    ("rhs", "where", "reason"),
    [
        (["a0 * x0 + y"], "rhs[0]", "column 11: unknown name 'y'"),
        (["a0 * x0(t - x0)"], "rhs[0]", "column "),
        (["a0 * x0", "x0"], "rhs", "has 2 expressions, expected 1"),
        (["a0 * x0 % 2"], "rhs[0]", "'%'"),
        (["__import__('os')"], "rhs[0]", "column 1"),
        (["a1 * x0(t - (h - t))"], "rhs[0]", "goes negative"),
        (["a1 * x0(t - (h + 1.5 * t))"], "rhs[0]", "rate"),
        (["a0 * u0(t - h)"], "rhs[0]", "no inputs"),
        ([], "rhs", "empty"),
        ("a0 * x0", "rhs", "expected a list"),
    ],
)
def test_bad_rhs_is_one_line_naming_key_and_column(rhs, where, reason):
    d = dict(EXAMPLE1_RHS, rhs=rhs, states=1)
    with pytest.raises(ScenarioError) as info:
        load_scenario(d)
    err = info.value
    assert err.where == where, str(err)
    assert reason in err.reason, err.reason
    assert "\n" not in str(err) and str(err).startswith(f"<dict>: {where}: ")


def test_a_parameter_with_a_reserved_name_is_refused_with_rhs():
    d = dict(EXAMPLE1_RHS, params={"a0": -0.5, "a1": 1.0, "h": 1.0, "exp": 2.0})
    with pytest.raises(ScenarioError, match=r"params\.exp: is a reserved name"):
        load_scenario(d)


def test_the_error_names_the_file(tmp_path):
    path = tmp_path / "plant.toml"
    path.write_text(
        'name = "plant"\ndt = 0.01\nduration = 1.0\n'
        'rhs = ["a * x0 + sin(x0"]\n\n[params]\na = 1.0\n'
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: rhs[0]: column ")


def test_structure_key_follows_the_expressions_not_the_values():
    a = load_scenario(EXAMPLE1_RHS)
    b = load_scenario(dict(EXAMPLE1_RHS, params={"a0": -2.0, "a1": 0.3, "h": 0.7}))
    c = load_scenario(dict(EXAMPLE1_RHS, rhs=["a0 * x0 + a1 * x0(t - h) ** 2"]))
    assert a.nonlinear.structure.key == b.nonlinear.structure.key
    assert a.nonlinear.structure.key != c.nonlinear.structure.key
    first = compile_structure(a.nonlinear.structure)
    assert compile_structure(b.nonlinear.structure) is first  # a new value compiles nothing
    assert first.path.read_text() == first.source
    assert "import os" not in first.source and "a0" not in first.source.split("import math")[1]


def run_python(code: str, **env) -> subprocess.CompletedProcess:
    full = dict(os.environ, **env)
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=full, timeout=600
    )


EPISODE = """
import numpy as np, gymnasium as gym, delay_env
env = gym.make("delay_env/DelayID-v0", scenario="mackey_glass")
env.reset(seed=0)
for _ in range(200):
    obs, r, term, trunc, info = env.step(np.array([0.7]))
print(repr(float(obs["x"][0])), repr(float(info["residual"][0])))
"""


SYMPY_LOADED = "import sys\nprint('sympy' in sys.modules)\n"


def test_a_second_process_loads_the_cached_code_without_rewriting_it(tmp_path):
    """...nor generating it again: sympy is not even imported."""
    cache = str(tmp_path / "cache")
    first = run_python(EPISODE + SYMPY_LOADED, **{CACHE_ENV: cache})
    assert first.returncode == 0, first.stderr
    (generated,) = (tmp_path / "cache" / "generated").glob("rhs_*.py")
    stamp = generated.stat().st_mtime_ns
    second = run_python(EPISODE + SYMPY_LOADED, **{CACHE_ENV: cache})
    assert second.returncode == 0, second.stderr
    assert first.stdout.split()[-1] == "True" and second.stdout.split()[-1] == "False"
    assert second.stdout.split()[:-1] == first.stdout.split()[:-1]
    assert generated.stat().st_mtime_ns == stamp
    assert list((tmp_path / "cache" / "generated").rglob("*.nbi")), "numba cached nothing"


@pytest.mark.parametrize(
    "damage",
    [lambda text: text[: len(text) // 2], lambda text: text.replace("pv[", "pv[1 + ", 1)],
    ids=["cut short", "edited"],
)
def test_a_damaged_cached_module_is_generated_again(tmp_path, monkeypatch, damage):
    """A cached module is used only when its last line's digest matches the rest."""
    from delay_env import compiled_rhs
    from delay_env.codegen import generate_source

    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    model = load_scenario("hutchinson").nonlinear
    path = compiled_rhs._writable_dir() / f"rhs_{model.structure.key}.py"
    want = generate_source(model.structure, model.readable())
    path.write_text(damage(want))
    assert compiled_rhs._cached_source(path) is None
    monkeypatch.setattr(compiled_rhs, "_COMPILED", {})
    compiled = compile_structure(model.structure, model.readable())
    assert compiled.source == want and path.read_text() == want


def test_plain_python_under_numba_disable_jit_gives_the_compiled_numbers(tmp_path):
    compiled = run_python(EPISODE, **{CACHE_ENV: str(tmp_path / "a")})
    plain = run_python(EPISODE, NUMBA_DISABLE_JIT="1", **{CACHE_ENV: str(tmp_path / "b")})
    assert compiled.returncode == 0 and plain.returncode == 0, plain.stderr
    got = [float(v) for v in plain.stdout.split()]
    want = [float(v) for v in compiled.stdout.split()]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


def test_an_unwritable_cache_falls_back_with_one_warning(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")  # a file where the directory should be: cannot be created
    code = (
        "import warnings, numpy as np\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    from delay_env.plant import simulate\n"
        "    from delay_env import load_scenario\n"
        "    tr = simulate(load_scenario('mackey_glass'), duration=0.2)\n"
        "print(len([x for x in w if 'cannot write generated code' in str(x.message)]))\n"
        "print(tr.x[-1, 0])\n"
    )
    out = run_python(code, **{CACHE_ENV: str(blocker / "sub")})
    assert out.returncode == 0, out.stderr
    count, value = out.stdout.split()
    assert count == "1" and np.isfinite(float(value))


def test_nonlinear_scenario_passes_gymnasiums_env_checker():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(gym.make("delay_env/DelayID-v0", scenario="saturation").unwrapped)


def assert_same_output_in_a_second_process(make: str, load: str) -> None:
    """``make`` pickles something and goes on with it; ``load``, run in another process,
    unpickles it and goes on the same way: both print the same."""
    first = run_python(make)
    assert first.returncode == 0, first.stderr
    second = run_python(load)
    assert second.returncode == 0, second.stderr
    assert second.stdout == first.stdout


def test_an_env_pickled_in_one_process_steps_in_another(tmp_path):
    """The packed plant holds machine-code addresses: unpickling must refresh them."""
    dump = tmp_path / "env.pkl"
    make = (
        "import pickle, numpy as np, gymnasium as gym, delay_env\n"
        "env = gym.make('delay_env/DelayID-v0', scenario='hutchinson').unwrapped\n"
        "env.reset(seed=2)\n"
        "for _ in range(50):\n"
        "    env.step(np.array([1.0, 2.0]))\n"
        f"pickle.dump(env, open({str(dump)!r}, 'wb'))\n"
        "obs = env.step(np.array([1.0, 2.0]))[0]\n"
        "print(repr(float(obs['x'][0])))\n"
    )
    load = (
        "import pickle, numpy as np, delay_env\n"
        "import delay_env.env\n"
        f"env = pickle.load(open({str(dump)!r}, 'rb'))\n"
        "obs = env.step(np.array([1.0, 2.0]))[0]\n"
        "print(repr(float(obs['x'][0])))\n"
    )
    assert_same_output_in_a_second_process(make, load)


def test_a_trajectory_pickled_in_one_process_evaluates_in_another(tmp_path):
    """A trajectory's f and d f / d theta call the generated code through its packed plant."""
    dump = tmp_path / "trajectory.pkl"
    make = (
        "import pickle, delay_env\n"
        "tr = delay_env.simulate(delay_env.load_scenario('mackey_glass'), seed=1, duration=2.0)\n"
        f"pickle.dump(tr, open({str(dump)!r}, 'wb'))\n"
        "f, jac = tr.rhs([0.9], [500, 1500]); print(repr(f.tolist()), repr(jac.tolist()))\n"
    )
    load = (
        "import pickle, delay_env\n"
        f"tr = pickle.load(open({str(dump)!r}, 'rb'))\n"
        "f, jac = tr.rhs([0.9], [500, 1500]); print(repr(f.tolist()), repr(jac.tolist()))\n"
    )
    assert_same_output_in_a_second_process(make, load)
