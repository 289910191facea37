"""One source per default: every neural preset starts from ``neural_base`` and names only what differs, and the
classes' Python defaults agree with the presets that set them (the base's values for the shared settings), but for
the deviations named here, each with its reason (docs/neural.md §presets)."""

import inspect
from importlib.resources import files

import pytest
import yaml

from torchrl_cmdp.algorithms import algorithms_with, get_algorithm
from torchrl_cmdp.modules import LagrangianAdvantage
from torchrl_cmdp.modules import multipliers as rules
from torchrl_cmdp.objectives import FOCOPSLoss, SMDPOLoss
from torchrl_cmdp.objectives.ppo import PerSampleClipPPOLoss
from torchrl_cmdp.optim import COCOB, CPOStep, NaturalGradient
from torchrl_cmdp.updates import KLStop

TABLES = files("torchrl_cmdp.conf") / "hyperparameters"
BASE = yaml.safe_load((TABLES / "neural_base.yaml").read_text())
PRESETS = algorithms_with("neural")

#: the class each preset section's entry builds (section → {its name key's value → class})
CLASSES = {
    "primal": {"smdpo": SMDPOLoss, "ppo_clip": PerSampleClipPPOLoss, "focops": FOCOPSLoss},
    "actor_optimizer": {"natural_gradient": NaturalGradient, "cpo": CPOStep, "cocob": COCOB},
    "dual": {"cocob": rules.COCOB, "pid": rules.PIDLagrangian},
}
NAME_KEY = {"primal": "loss", "actor_optimizer": "name", "dual": "rule"}
#: (class, argument) → why its Python default is not the neural presets' value
DEVIATIONS = {
    ("SMDPOLoss", "kl_estimator"): "the paper's surrogate (A + 1/η) log r; the presets take SPMA's (r − 1) − log r",
    ("SMDPOLoss", "clip_epsilon"): "the paper's sMDPO is unclipped; the presets bound r as PPO does",
    ("PerSampleClipPPOLoss", "entropy_coeff"): "TorchRL's ClipPPOLoss default; OmniSafe's PPO-Lag has no entropy term",
    ("COCOB", "alpha"): "Orabona & Tommasi's 100 warm-up steps; a policy needs 10⁴ (docs/algorithms.md §CBP)",
    ("COCOB", "faithful"): "the dual's reference-code quirk (w_t = w₁) by default; the presets bet textbook COCOB",
    ("COCOB", "projected"): "the reference code's unprojected sum by default; CBP's preset bets on λ ≥ 0 (§CBP)",
    ("LagrangianAdvantage", "standardize"): "the paper's tabular and linear steps mix raw Q; networks standardise",
    ("LagrangianAdvantage", "rescale"): "the paper's mix has no 1/(1 + Σλ); the neural presets (OmniSafe's) do",
}


def _defaults(cls) -> dict:
    """The keyword defaults of ``cls.__init__`` and of the bases it passes ``**kwargs`` on to (TorchRL's)."""
    defaults: dict = {}
    for klass in reversed(cls.__mro__):
        if "__init__" in vars(klass) and klass is not object:
            parameters = inspect.signature(vars(klass)["__init__"]).parameters.items()
            defaults.update({k: p.default for k, p in parameters if p.default is not inspect.Parameter.empty})
    return defaults


@pytest.mark.parametrize("name", PRESETS)
def test_every_neural_preset_starts_from_the_base_and_names_only_what_differs(name):
    own = yaml.safe_load((TABLES / f"neural_{name}.yaml").read_text())
    assert own.pop("defaults") == ["neural_base", "_self_"]
    repeated = [k for k, v in own.items() if k in BASE and not isinstance(v, dict) and v == BASE[k]]
    repeated += [f"lagrangian.{k}" for k, v in own.get("lagrangian", {}).items() if v == BASE["lagrangian"][k]]
    assert repeated == []
    merged = get_algorithm(name).defaults("neural")
    for key, value in BASE.items():  # what the preset does not name is the base's
        if key not in own:
            assert merged[key] == value
    assert merged["lagrangian"] == {**BASE["lagrangian"], **own.get("lagrangian", {})}


def test_python_defaults_agree_with_the_presets_but_for_the_named_deviations():
    found = set()

    def compare(cls, values):
        for argument, default in _defaults(cls).items():
            if argument in values and values[argument] != default:
                found.add((cls.__name__, argument))

    for name in PRESETS:
        preset = get_algorithm(name).defaults("neural")
        for section, classes in CLASSES.items():
            cls = classes.get(preset[section][NAME_KEY[section]])
            if cls is not None:
                compare(cls, preset[section])
    # the shared settings: the base's values (a preset that sets another says so in its own table)
    compare(LagrangianAdvantage, BASE["lagrangian"])
    compare(KLStop, {"target_kl": BASE["target_kl"], "check": BASE["kl_check"]})
    assert found == set(DEVIATIONS)
