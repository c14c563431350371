"""Open-loop playback of a logged or generated torque."""

from __future__ import annotations

from ._base import AbstractController, Sample


class Playback(AbstractController):
    """command = sample.torque: the recorded input, replayed sample by sample."""

    def init(self, sample: Sample):
        return ()

    def step(self, state, sample: Sample, sample_period: float):
        return state, sample.torque
