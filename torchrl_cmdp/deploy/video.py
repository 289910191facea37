"""Watching a trained policy: one evaluation episode per seed rendered to an mp4 through TorchRL's recorder
(docs/conventions.md §video).

The env renders ``rgb_array`` frames (gymnasium's ``render_mode``; MuJoCo headless through ``MUJOCO_GL=egl``), TorchRL's
``PixelRenderTransform`` writes them under ``pixels`` at every step and TorchRL's ``VideoRecorder`` collects them and
hands the video to a logger: :class:`MP4Logger`, a TorchRL ``Logger`` whose ``log_video`` encodes an mp4 with
imageio's ffmpeg (TorchRL's own ``CSVLogger`` writes mp4 through torchcodec, which has no build for this torch).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torchrl.envs import EnvBase
from torchrl.record import PixelRenderTransform, VideoRecorder
from torchrl.record.loggers import Logger

from torchrl_cmdp.deploy.env import make_task_env
from torchrl_cmdp.deploy.evaluation import evaluation_policy, run_episodes, seed_evaluation
from torchrl_cmdp.io.files import first_line


class RendererUnavailable(ValueError):
    """The env cannot render frames here (no renderer, no video encoder): the message says how to get one."""


class MP4Logger(Logger):
    """A TorchRL logger that writes each ``log_video`` as ``<log_dir>/<name>.mp4`` (imageio + ffmpeg), and nothing
    else (scalars are ``metrics.csv``'s)."""

    def __init__(self, log_dir: str | os.PathLike, fps: int = 30) -> None:
        self.fps = int(fps)
        self.written: list[Path] = []
        super().__init__(exp_name="video", log_dir=str(log_dir))

    def _create_experiment(self) -> None:
        Path(self.log_dir).mkdir(parents=True, exist_ok=True)

    def log_video(self, name: str, video: torch.Tensor, step: int | None = None, **kwargs: Any) -> None:
        """``video [1, T, *batch, C, H, W]`` (``VideoRecorder.dump``'s layout, one env) as an mp4 of ``T`` frames."""
        frames = video.reshape(video.shape[1], -1, *video.shape[-3:])[:, 0]  # [T, C, H, W] of the first env
        frames = frames.permute(0, 2, 3, 1).to(torch.uint8).numpy()
        path = Path(self.log_dir) / f"{name}.mp4"
        writer = _imageio_writer(path, kwargs.get("fps", self.fps))
        with writer:
            for frame in frames:
                writer.append_data(frame)
        self.written.append(path)

    def log_scalar(self, name: str, value: float, step: int | None = None) -> None:  # noqa: ARG002
        return None

    def log_hparams(self, cfg: Any) -> None:  # noqa: ARG002
        return None

    def log_histogram(self, name: str, data: Sequence, **kwargs: Any) -> None:  # noqa: ARG002
        return None

    def __repr__(self) -> str:
        return f"MP4Logger(log_dir={self.log_dir!r})"


def check_video_encoder() -> None:
    """Raise :class:`RendererUnavailable` (one line: how to install it) unless imageio and its ffmpeg import."""
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg  # noqa: F401 - the ffmpeg binary imageio encodes with
    except ImportError as error:
        raise RendererUnavailable(
            f"video=true needs imageio and its ffmpeg: pip install -e '.[video]' ({error})."
        ) from None


def _imageio_writer(path: Path, fps: int) -> Any:
    check_video_encoder()
    import imageio.v2 as imageio

    return imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=1)


def _frames(rendered: Any, batch: tuple[int, ...]) -> torch.Tensor:
    """A vector env's rendered frames (one ``[H, W, 3]`` array per env) in the env's batch ``[*batch, H, W, 3]``."""
    import numpy as np

    if rendered is None:
        raise RendererUnavailable("the env rendered nothing (its render_mode must be 'rgb_array').")
    array = np.asarray(rendered)
    return torch.from_numpy(np.ascontiguousarray(array.reshape(*batch, *array.shape[-3:])))


def make_video_env(env: Mapping[str, Any], batched: bool) -> EnvBase:
    """One env of a run's task (batch ``[1, 1]``, ``[1]`` for a run without a seed dim) rendering ``rgb_array``."""
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless MuJoCo (read when mujoco first renders)
    try:
        return make_task_env(
            env, problems=1 if batched else None, envs_per_seed=1, normalize_observations=False,
            render_mode="rgb_array",
        )  # fmt: skip
    except (TypeError, ValueError) as error:
        raise RendererUnavailable(
            f"env {env.get('name')!r} cannot render ({error}); video=true needs a gymnasium env with rgb_array "
            "rendering (the torch-native CartPole draws nothing)."
        ) from None


class EpisodeVideos:
    """Renders evaluation episodes to mp4s, one env for all of them (batch ``[1, 1]``; ``[1]`` for a run without a seed
    dim): MuJoCo's headless GL contexts do not survive being made and closed one per video in a process (the fourth
    renders black, measured), so one env with one renderer records every video.

    Args:
        env: a run's env settings (a policy file's ``config["env"]``).
        batched: whether the run's env had a seed dim.
        directory: where the mp4s go.
        fps: frames per second.
    """

    def __init__(self, env: Mapping[str, Any], batched: bool, directory: str | os.PathLike, fps: int = 30) -> None:
        check_video_encoder()
        self.env = make_video_env(env, batched)
        self.logger = MP4Logger(directory, fps=fps)
        batch = tuple(self.env.batch_size)
        self.env.append_transform(PixelRenderTransform(out_keys=["pixels"], preproc=lambda a: _frames(a, batch)))
        self.recorder = VideoRecorder(self.logger, tag="video", in_keys=["pixels"], skip=1)
        self.env.append_transform(self.recorder)

    def record(
        self, record: Mapping[str, Any], seed: int, name: str, exploration: str = "deterministic"
    ) -> tuple[Path, int]:
        """Seed ``seed``'s first evaluation episode (the start state of its episode 0 in ``eval.csv``) as
        ``<directory>/<name>.mp4``; returns the file and its frame count (the reset frame and one per step, and the
        frame of the reset after the episode's end)."""
        policy = evaluation_policy(record, [seed], exploration)
        seed_evaluation(self.env, policy, [seed])
        self.recorder.obs = []
        try:
            run_episodes(policy, self.env, exploration=exploration)
        except RendererUnavailable:
            raise
        except Exception as error:  # the renderer's own failure: no display, no EGL, an env without rgb_array
            raise RendererUnavailable(
                f"the env could not render ({type(error).__name__}: {first_line(error)}); MuJoCo renders headless with "
                "MUJOCO_GL=egl (Mesa's EGL: apt-get install libegl1) or MUJOCO_GL=osmesa."
            ) from None
        frames = len(self.recorder.obs)
        self.recorder.tag = name
        self.recorder.dump()
        if not frames or not self.logger.written:
            raise RendererUnavailable("the env rendered no frames (is its render_mode 'rgb_array'?).")
        return self.logger.written[-1], frames

    def close(self) -> None:
        self.env.close()
