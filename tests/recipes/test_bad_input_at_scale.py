"""Bad input at scale (docs/conventions.md §bad input): every hyperparameter of every neural preset and every setting
of the safe-control recipe (the run, the networks, GAE, the collector, the env) given bad values — negative, zero,
NaN, ±inf, a string, a list, missing — is refused in one line naming the setting, with nothing written.

The cases are generated from the presets and the schemas; a value a setting's rule allows (zero where zero is
legal, a list for a list setting) is no bad case and is left out, so each case below must be refused."""

import copy
import math

import pytest
from safe_control import experiment as safe_control_experiment

from reproduction.runs import ConfigError
from reproduction.schemas import SAFE_CONTROL, SAFE_CONTROL_REQUIRED
from tests.conftest import compose_recipe
from torchrl_cmdp.algorithms import algorithms_with, flatten_sections, get_algorithm, neural_hyperparameter_schema

BAD = {"negative": -1, "zero": 0, "nan": math.nan, "inf": math.inf, "-inf": -math.inf, "string": "abc", "list": [1, 2]}
MISSING = object()
BASE = (
    *("env.envs_per_seed=2", "env.steps_per_env=20", "algorithm.minibatch_size=20", "seeds=[1]", "iterations=1"),
    *("progress=false", "figure=false", "eval_every=0"),
)
ALGORITHM_SCHEMA = neural_hyperparameter_schema()


def _cases() -> list[tuple[str, str, str, object]]:
    """(env, algorithm, setting, bad value) for every setting and every value its rule refuses."""
    cases = []
    for preset in algorithms_with("neural"):
        for name in flatten_sections(get_algorithm(preset).defaults("neural")):
            rule = ALGORITHM_SCHEMA[name]  # every preset setting has a rule (a new one without fails here)
            cases += [("cartpole", preset, f"algorithm.{name}", v) for v in BAD.values() if rule.problem(v)]
    for env in ("cartpole", "halfcheetah_velocity"):
        keys = set(compose_recipe("safe_control", f"env={env}")["env"])
        for name, rule in SAFE_CONTROL.items():
            if name.startswith("env.") and name.split(".", 1)[1] not in keys:
                continue
            values = [v for v in BAD.values() if rule.problem(v)]
            cases += [(env, "smdpo", name, v) for v in (*values, *([MISSING] if name in SAFE_CONTROL_REQUIRED else []))]
    return cases


CASES = _cases()


def test_there_are_at_least_300_cases():
    assert len(CASES) >= 300, len(CASES)


def _set(cfg: dict, dotted: str, value: object) -> None:
    *path, leaf = dotted.split(".")
    for part in path:
        cfg = cfg[part]
    if value is MISSING:
        del cfg[leaf]
    else:
        cfg[leaf] = value


_BASES: dict[tuple[str, str], dict] = {}


@pytest.mark.parametrize(
    "env,preset,name,value", CASES, ids=[f"{e}-{p}-{n}={'missing' if v is MISSING else v}" for e, p, n, v in CASES]
)
def test_a_bad_value_is_one_line_naming_the_setting_and_nothing_is_written(tmp_path, env, preset, name, value):
    if (env, preset) not in _BASES:
        _BASES[env, preset] = compose_recipe("safe_control", f"env={env}", f"algorithm={preset}", *BASE)
    cfg = copy.deepcopy(_BASES[env, preset])
    _set(cfg, name, value)
    with pytest.raises(ConfigError) as error:
        safe_control_experiment(cfg, tmp_path / "run")
    message = str(error.value)
    assert "\n" not in message and name in message, message
    assert any(word in message for word in ("must be", "missing")), message
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())
