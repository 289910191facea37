"""A small batched CartPole run of any neural registry entry, for the algorithm tests: 2 seeds × 2 envs × 25 steps,
8-unit networks, each seed's actions from its own stream (as the recipe's)."""

from tests.conftest import CARTPOLE, CRITIC, NET
from torchrl_cmdp.algorithms import get_algorithm

STEPS = 25  # per env and iteration: 50 samples per seed


def cartpole_run(algorithm: str, preset: dict):
    """``OnPolicyPrimalDual`` of ``algorithm``'s neural builder with the hyperparameters ``preset``."""
    from torchrl_cmdp.envs.safe import constraints_of, make_cartpole
    from torchrl_cmdp.estimators.advantages import ConstrainedGAE
    from torchrl_cmdp.estimators.on_policy import GAEEpisodeEstimator
    from torchrl_cmdp.modules.networks import make_actor, make_critic
    from torchrl_cmdp.modules.sampling import PerProblemSampler
    from torchrl_cmdp.objectives import ConstrainedCriticLoss
    from torchrl_cmdp.optim import ProblemAdam
    from torchrl_cmdp.trainers import OnPolicyPrimalDual, make_collector

    env = make_cartpole(problems=2, envs_per_seed=2, **CARTPOLE)
    actor = make_actor(4, env.action_spec, seeds=[1, 2], **{**NET, "num_cells": [8]})
    critic, cost_critic = (
        make_critic(4, 1, "state_value", seeds=[1, 2], **{**CRITIC, "num_cells": [8]}),
        make_critic(4, 2, "cost_value", seeds=[1, 2], **{**CRITIC, "num_cells": [8]}),
    )
    critic_loss = ConstrainedCriticLoss(critic, cost_critic, reduction="none", functional=False)
    parts = get_algorithm(algorithm).neural(
        actor, critic_loss, ProblemAdam(critic_loss.parameters(), lr=1e-3), constraints_of(env), (2,), 2 * STEPS,
        "cpu", **preset,
    )  # fmt: skip
    policy = PerProblemSampler(actor, 2)
    collector = make_collector("single", env, policy, frames_per_batch=2 * 2 * STEPS)
    estimator = GAEEpisodeEstimator(ConstrainedGAE(critic, cost_critic), (2,), 2)
    return OnPolicyPrimalDual(
        env, collector, policy, estimator, parts.multiplier, parts.primal_update, seeds=[1, 2], reseed=True,
        device="cpu",
    )  # fmt: skip
