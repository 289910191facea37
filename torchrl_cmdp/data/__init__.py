"""Replay for off-policy updates: TorchRL's buffer with one random stream per seed (docs/off_policy.md §replay)."""

from torchrl_cmdp.data.replay import PerSeedSampler, PerSeedStorage, make_replay_buffer

__all__ = ["PerSeedSampler", "PerSeedStorage", "make_replay_buffer"]
