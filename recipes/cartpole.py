"""CartPole with two constraints: sMDPO, GDA or CBP with tile-coded linear policies (paper's Table 3 / Figure 3).

python recipes/cartpole.py                              # sMDPO, Table-3 defaults, 5 seeds, T = 150, N = 50
python recipes/cartpole.py algorithm=cbp trajectories=20
python recipes/cartpole.py -m algorithm=smdpo,gda,cbp   # Hydra multirun, one job per algorithm

Reads top to bottom (docs/reference.md §3–§6): :func:`build` makes the env with its constraint transform, the tile
coder, the algorithm's linear parts (policy, primal step, dual rule), the actor, the multiplier, the LSTDQ estimator
and TorchRL's collector; :func:`train` is the loop — collect, estimate, primal step with ``λ_t``, dual step (the
reference code's order), a row per seed; :func:`experiment` runs them in a run directory.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import hydra
import torch
from omegaconf import DictConfig
from torchrl.envs import TransformedEnv
from tqdm.auto import tqdm

from reproduction.launchers import exit_if_launcher_unavailable
from reproduction.runs import ConfigError, already_complete, finish_run, preflight, run_job, start_run, write_partial
from torchrl_cmdp.algorithms import check_hyperparameters, flatten_sections, get_algorithm
from torchrl_cmdp.envs.cartpole import CartPoleCMDP
from torchrl_cmdp.estimators.on_policy import LSTDQTrajectoryEstimator
from torchrl_cmdp.io.checkpoint import Checkpoints, MetricsCSV
from torchrl_cmdp.io.loggers import MetricsLogger
from torchrl_cmdp.io.store import RunStore
from torchrl_cmdp.io.tables import Table
from torchrl_cmdp.modules.linear import make_linear_actor
from torchrl_cmdp.modules.multipliers import LagrangeMultiplier
from torchrl_cmdp.trainers.collectors import make_collector
from torchrl_cmdp.trainers.on_policy import OnPolicyPrimalDual
from torchrl_cmdp.transforms.constraints import cartpole_constraints
from torchrl_cmdp.transforms.tile_coding import TileCoder
from torchrl_cmdp.utils import check_count, check_number, check_seeds

#: the metrics that make CartPole's rows: ``return``, ``cv_k``, ``lam_k``, ``episode_length``
CARTPOLE_METRICS = ("discounted_return", "violation", "multiplier", "episode_length")


def build(cfg: Mapping[str, Any]) -> tuple[OnPolicyPrimalDual, dict[str, Any]]:
    """The run's parts from the configuration, every value checked where it is read; returns them with the
    algorithm's hyperparameters (Table 3's, overridden)."""
    overrides = dict(cfg["algorithm"])
    name = overrides.pop("name")
    hyperparameters = check_hyperparameters(name, overrides, setting="cartpole")
    seeds = check_seeds(cfg["seeds"])
    trajectories = check_count(cfg["trajectories"], "trajectories")
    gamma = check_number(cfg["gamma"], "gamma", low=0.0, high=1.0, low_inclusive=False, high_inclusive=False)
    max_multiplier = check_number(cfg["max_multiplier"], "max_multiplier", low=0.0, low_inclusive=False)

    # env: [seeds, trajectories] CartPoles, each seed its own start-state stream; the constraint transform adds
    # cost[..., 2] (the reference code's utilities 1[in the bands], 1[|θ| ≤ 4°], or indicator costs)
    transform = cartpole_constraints(form=cfg["constraint_form"], dtype=torch.float64)
    env = TransformedEnv(
        CartPoleCMDP(
            batch_size=(len(seeds), trajectories),
            max_episode_steps=check_count(cfg["max_episode_steps"], "max_episode_steps"),
            problem_seeds=seeds,
        ),
        transform,
    )

    # the policy and its steps: the algorithm's linear parts on tile-coded features (docs/reference.md §4)
    tile_coding = dict(cfg["tile_coding"])
    unknown = set(tile_coding) - {"n_tilings", "tiles", "table_size"}
    if unknown:
        raise ValueError(f"unknown tile_coding key(s) {sorted(unknown)}; accepted: n_tilings, tiles, table_size.")
    coder = TileCoder(**tile_coding)
    parts = get_algorithm(name).linear(seeds, coder, transform.constraints, gamma, max_multiplier, **hyperparameters)
    actor = make_linear_actor(parts.policy, coder, seeds=seeds)  # one action stream per seed
    multiplier = LagrangeMultiplier(
        transform.constraints,
        parts.rule,
        max_multiplier,
        batch_shape=(len(seeds),),
        initial_multiplier=check_number(cfg["initial_multiplier"], "initial_multiplier", low=0.0),
    )

    # estimation and collection: the first episode of each row, its Monte-Carlo returns and LSTDQ's Q-weights;
    # TorchRL's collector runs π_t for one horizon per env and iteration
    estimator = LSTDQTrajectoryEstimator(actor, coder, gamma, check_number(cfg["ridge"], "ridge", low=0.0))
    collector = make_collector(
        "single", env, actor, frames_per_batch=env.batch_size.numel() * env.max_episode_steps, device="cpu"
    )
    run = OnPolicyPrimalDual(
        env, collector, actor, estimator, multiplier, parts.primal_step, seeds=seeds, reseed=False, device="cpu"
    )
    return run, {**flatten_sections(hyperparameters), "trajectories": trajectories}


def train(
    run: OnPolicyPrimalDual,
    iterations: int,
    metrics: MetricsCSV,
    checkpoints: Checkpoints,
    logger: MetricsLogger | None = None,
    progress: bool = False,
) -> None:
    """The loop, every seed at once, from the checkpoint's iteration (docs/reference.md §5): collect with ``π_t``,
    estimate, the primal step with ``λ_t`` and then the dual step (the reference code's order), a row per seed."""
    start = checkpoints.resume(run, metrics)
    for t in tqdm(range(start, iterations), desc="cartpole", disable=not progress):
        tic = time.perf_counter()
        data = run.collect()  # [seeds, trajectories, horizon] from fresh resets
        estimates = run.estimate(t, data)  # Monte-Carlo V̂_r, V̂_c (the reported Return, CV) and LSTDQ's weights
        lam = run.multiplier.value.clone()
        diagnostics = run.primal_step(t, data, estimates)  # sMDPO's m steps, NPG or KT on Q_L with λ_t
        run.dual_step(run.cost_estimate(estimates))  # λ_{t+1}
        row = run.metrics(estimates, lam, time.perf_counter() - tic, diagnostics)
        rows = metrics.append(t, row.select(*CARTPOLE_METRICS), keep=run.alive)  # a diverged seed's rows end
        if logger is not None:
            logger.log(rows)  # TorchRL's logger beside metrics.csv (logger=tensorboard|wandb|mlflow)
        checkpoints.after(t + 1, run, metrics)


def experiment(cfg: Mapping[str, Any], run_dir: str | Path) -> Table | None:
    """Run the CartPole experiment of ``cfg`` in ``run_dir``: ``metrics.csv`` (one row per seed and iteration; a
    diverged seed's rows end before it diverged), ``policy.pt``, ``complete.json`` and ``figure.png``. A directory
    that already holds this run complete is left alone (``None``); ``checkpoint_every = k`` saves the whole state
    every ``k`` iterations and a re-launch continues from it; a failed run leaves ``metrics.partial.csv``."""
    store = RunStore(run_dir)
    if already_complete(cfg, store):
        return None
    try:  # every value is checked, naming its parameter, before anything runs
        run, hyperparameters = build(cfg)
        iterations = check_count(cfg["iterations"], "iterations")
        logger = MetricsLogger(cfg["logger"], run_dir, f"cartpole_{cfg['algorithm']['name']}", id_columns=("seed",))
        checkpoints = start_run(cfg, store)
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from err

    name = cfg["algorithm"]["name"]
    metrics = MetricsCSV(None, hyperparameters, [{"algorithm": name, "seed": s} for s in run.seeds])
    try:
        train(run, iterations, metrics, checkpoints, logger, progress=cfg["progress"])
    except BaseException:
        write_partial(store, metrics.table())
        raise
    finally:
        run.shutdown()
        logger.flush()

    table = metrics.table()
    diverged = [
        {"config": hyperparameters, "seed": run.seeds[b], "iteration": int(run.diverged_at[b])}
        for b in (~run.alive).nonzero().flatten().tolist()
    ]
    state = {"actor": run.actor.state_dict(), "multiplier": run.multiplier.state_dict()}
    policies = {"kind": "linear", "seeds": run.seeds, "state": state}

    def figure(path: Path) -> None:
        from reproduction.figures import cartpole_figure

        cartpole_figure([table], path)

    finish_run(store, cfg, table, policies, diverged, len(run.seeds), figure)
    return table


@hydra.main(config_path="config/cartpole", config_name="cartpole", version_base=None)
def main(cfg: DictConfig) -> None:
    run_job("cartpole", experiment, cfg)


if __name__ == "__main__":
    exit_if_launcher_unavailable("cartpole")
    preflight("cartpole")
    main()
