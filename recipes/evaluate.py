"""Evaluate a trained run's policies: deterministic (or random) episodes per seed from the evaluation streams.

python recipes/evaluate.py run_dir=outputs/safe_control/...       # 10 deterministic episodes per seed, both policies
python recipes/evaluate.py run_dir=D episodes=20 exploration=random seeds=[1]
python recipes/evaluate.py run_dir=D video=true                   # + an mp4 per seed in D/videos (MUJOCO_GL=egl)
python recipes/evaluate.py run_dir=D +env_overrides.max_episode_steps=500  # the run's env with a setting changed

Reads top to bottom (docs/conventions.md §evaluation): for each policy file of the run (``policy.pt``, the final
policy; ``best_policy.pt``, each seed's best feasible one) — the run's env rebuilt from the file with its constraint
transform, one env per episode and seed; the episodes of every seed at once under TorchRL's exploration type; a row
per seed and episode into ``<run_dir>/eval.csv`` (the rows of this policy and exploration replaced, the others
kept); the summary printed. Nothing else in the run directory is written, except the videos.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import hydra
import torch
from omegaconf import DictConfig

from reproduction.runs import ConfigError, run_job
from torchrl_cmdp.deploy.env import check_observation_size, make_task_env
from torchrl_cmdp.deploy.evaluation import check_exploration, eval_rows, evaluate_record, merge_eval_csv, summary
from torchrl_cmdp.deploy.policy import policy_path, select_seeds
from torchrl_cmdp.deploy.video import EpisodeVideos, RendererUnavailable, check_video_encoder
from torchrl_cmdp.envs.safe import constraints_of
from torchrl_cmdp.io.policy import PolicyFileError, read_policy
from torchrl_cmdp.utils import check_count

log = logging.getLogger(__name__)


def evaluate(cfg: Mapping[str, Any], run_dir: Path) -> list[dict[str, Any]]:
    """Evaluate ``cfg["policies"]`` of ``run_dir``; returns the rows written to ``eval.csv``."""
    episodes = check_count(cfg["episodes"], "episodes")
    exploration = cfg["exploration"]
    check_exploration(exploration)
    policies = list(cfg["policies"])
    for name in policies:
        policy_path(run_dir, name)  # an unknown policy name is refused before any work
    if cfg["video"]:
        check_video_encoder()
    written: list[dict[str, Any]] = []
    videos: EpisodeVideos | None = None
    for name in policies:
        path = policy_path(run_dir, name)
        if name == "best_policy" and not path.is_file() and policy_path(run_dir).is_file():
            log.info("%s: no best_policy.pt (the run evaluated nothing during training): skipped", run_dir)
            continue
        record = read_policy(path, kind="neural")
        positions, _ = select_seeds(record, cfg["seeds"])
        seeds = [record["seeds"][p] for p in positions]
        batched = record["config"]["batched"]
        settings = {**record["config"]["env"], **dict(cfg["env_overrides"])}

        # the run's env, an env per episode and seed; the episodes; a row per seed and episode
        env = make_task_env(
            settings, problems=len(seeds) if batched else None, envs_per_seed=episodes, normalize_observations=False
        )
        check_observation_size(env, record)
        result = evaluate_record(record, env, seeds=seeds, exploration=exploration)
        rows = eval_rows(None, seeds, episodes, name, exploration).append(0, result.reshape(-1))
        trained = record["iteration"]
        for row in rows:  # the iterations the policy trained (a best policy: each seed its own)
            row["iteration"] = trained if isinstance(trained, int) else trained[record["seeds"].index(row["seed"])]
        written += rows
        print_summary(name, exploration, seeds, result, constraints_of(env))
        print(f"wrote {merge_eval_csv(run_dir / 'eval.csv', rows)}")  # before the videos: a failing one costs none
        if cfg["video"]:  # one rendering env for every video of the run
            videos = videos or EpisodeVideos(settings, batched, run_dir / "videos", fps=cfg["fps"])
            for seed in seeds:
                video, frames = videos.record(record, seed, f"{name}_seed{seed}", exploration)
                print(f"  video seed {seed}: {video} ({frames} frames, {video.stat().st_size / 1e3:.0f} kB)")
    if videos is not None:
        videos.close()
    return written


def print_summary(name: str, exploration: str, seeds: list[int], result: Any, constraints: Any) -> None:
    """Per seed and over every episode: mean ± s.e. of the return and of each cost, and the share of episodes
    within each budget."""
    means = summary(result, constraints)
    pooled = summary(result.reshape(1, -1), constraints)
    print(f"{name} ({exploration}, {result.shape[-1]} episodes per seed):")
    for label, stats in [*((f"seed {s}", means[i]) for i, s in enumerate(seeds)), ("all", pooled[0])]:
        costs = ", ".join(
            f"cost_{k} {stats['eval_cost'][k]:.2f} ± {stats['eval_cost_se'][k]:.2f} (budget {c.threshold:g}, "
            f"{stats['eval_within_budget'][k]:.0%} within)"
            for k, c in enumerate(constraints)
        )
        print(f"  {label}: return {stats['eval_return']:.2f} ± {stats['eval_return_se']:.2f}; {costs}")


def experiment(cfg: Mapping[str, Any], run_dir: Path) -> list[dict[str, Any]]:
    try:
        torch.manual_seed(0)  # nothing here draws from torch's generator; fixed all the same
        return evaluate(cfg, Path(cfg["run_dir"]))
    except (ValueError, PolicyFileError, RendererUnavailable) as error:  # one line naming what is wrong
        raise ConfigError(str(error)) from error


@hydra.main(config_path="config/evaluate", config_name="evaluate", version_base=None)
def main(cfg: DictConfig) -> None:
    run_job("evaluate", experiment, cfg)


if __name__ == "__main__":
    main()
