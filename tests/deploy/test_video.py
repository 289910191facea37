"""Watching a trained policy: ``recipes/evaluate.py video=true`` renders each seed's first evaluation episode to an
mp4 through TorchRL's PixelRenderTransform and VideoRecorder (headless MuJoCo, docs/conventions.md §video)."""

import pytest
from evaluate import experiment as evaluate_experiment
from safe_control import experiment as safe_control_experiment

from reproduction.runs import ConfigError
from tests.conftest import compose_recipe

pytestmark = pytest.mark.slow


def _frames(path):
    """The mp4's frames through imageio's ffmpeg, decoded as ``[H, W, 3]`` uint8 arrays."""
    import imageio_ffmpeg
    import numpy as np

    reader = imageio_ffmpeg.read_frames(str(path))
    width, height = next(reader)["size"]
    return [np.frombuffer(frame, np.uint8).reshape(height, width, 3) for frame in reader]


def test_video_true_writes_an_mp4_per_seed_of_the_episode_evaluated(tmp_path):
    run = tmp_path / "run"
    train = (
        *("env=halfcheetah_velocity", "seeds=[1,2]", "iterations=1", "env.envs_per_seed=1", "env.steps_per_env=50"),
        *("algorithm.minibatch_size=50", "eval_every=0", "progress=false", "figure=false"),
    )
    safe_control_experiment(compose_recipe("safe_control", *train), run)
    cfg = compose_recipe(
        "evaluate", f"run_dir={run}", "episodes=2", "video=true", "policies=[policy]",
        "+env_overrides.max_episode_steps=40",
    )  # fmt: skip
    rows = evaluate_experiment(cfg, run)
    assert {int(r["episode_length"]) for r in rows} == {40}
    for seed in (1, 2):
        frames = _frames(run / "videos" / f"policy_seed{seed}.mp4")
        # the reset frame, one per step and the frame of the reset after the episode's end
        assert len(frames) == 42 and frames[0].shape == (480, 480, 3)
        assert all(frame.mean() > 50 for frame in frames)  # rendered, not black


def test_an_env_that_cannot_render_is_one_line(tmp_path):
    run = tmp_path / "run"
    train = ("seeds=[1]", "iterations=1", "env.envs_per_seed=2", "env.steps_per_env=50", "algorithm.minibatch_size=50")
    safe_control_experiment(
        compose_recipe("safe_control", *train, "eval_every=0", "progress=false", "figure=false"), run
    )
    with pytest.raises(ConfigError, match=r"env 'cartpole' cannot render .*the torch-native CartPole draws nothing"):
        evaluate_experiment(compose_recipe("evaluate", f"run_dir={run}", "video=true", "episodes=1"), run)
