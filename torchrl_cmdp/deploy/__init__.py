"""A trained policy taken away from its run: saved, rebuilt, evaluated and exported (docs/conventions.md §policy
files, §evaluation, §export).

``load_policy(run_dir, seed=1)`` is the TorchRL module (observation normalisation included), ``load_env(run_dir,
seed=1)`` the env it trained on with its constraint transform; ``evaluate_record`` runs evaluation episodes from the
evaluation stream; ``EpisodeVideos`` renders them to mp4s; ``export_policy`` writes a ``torch.export`` program that
needs plain torch only.
"""

from torchrl_cmdp.deploy.env import load_env, make_task_env
from torchrl_cmdp.deploy.evaluation import (
    BestFeasiblePolicy,
    TrainingEvaluation,
    evaluate_record,
    evaluation_seed,
    run_episodes,
    summary,
)
from torchrl_cmdp.deploy.export import DeterministicPolicy, export_policy
from torchrl_cmdp.deploy.policy import (
    ObservationScaler,
    build_policy,
    deterministic_actions,
    load_policy,
    policy_record,
)
from torchrl_cmdp.deploy.video import EpisodeVideos, MP4Logger

__all__ = [
    "BestFeasiblePolicy",
    "DeterministicPolicy",
    "EpisodeVideos",
    "MP4Logger",
    "ObservationScaler",
    "TrainingEvaluation",
    "build_policy",
    "deterministic_actions",
    "evaluate_record",
    "evaluation_seed",
    "export_policy",
    "load_env",
    "load_policy",
    "make_task_env",
    "policy_record",
    "run_episodes",
    "summary",
]
