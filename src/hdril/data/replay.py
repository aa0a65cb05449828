"""Seeing and re-checking stored demos: GIF playback and re-simulation from the stored seed."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdril.data.generate import GeneratorSpec, pad_ticks
from hdril.data.reader import DemoDataset
from hdril.sim.playback import playback_frames
from hdril.sim.render import Camera


def render_demo(
    path: Path, k: int, out: Path, *, camera: Camera | None = None, fps: float = 10.0
) -> Path:
    import imageio.v3 as iio

    dataset = DemoDataset(path)
    demo = dataset.demo(k)
    spec = GeneratorSpec.from_resolved(dataset.meta.generator_config)
    generator = spec.make_generator(visual=True)
    try:
        ticks = dataset.meta.sequence_ticks(int(demo["sequence"]))  # not the file's padding
        frames = list(
            playback_frames(
                generator, demo["states"][:ticks], demo["joint_positions"][:ticks], camera
            )
        )
    finally:
        generator.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    # Written beside the target and moved over it: a failure never leaves half a file there.
    with tempfile.NamedTemporaryFile(dir=out.parent, suffix=".gif", delete=False) as scratch:
        partial = Path(scratch.name)
    try:
        iio.imwrite(partial, np.stack(frames), duration=1000.0 / fps, loop=0, extension=".gif")
        os.replace(partial, out)
    finally:
        partial.unlink(missing_ok=True)
    return out


@dataclass(frozen=True)
class ReplayResult:
    index: int
    attempt: int
    max_abs_difference: float


def resimulate(path: Path, k: int) -> ReplayResult:
    """Run demo ``k`` again from (root seed, split, index, attempt) and compare its states."""
    dataset = DemoDataset(path)
    demo = dataset.demo(k)
    meta = dataset.meta
    generator = GeneratorSpec.from_resolved(meta.generator_config).make_generator()
    try:
        index, attempt = int(demo["index"]), int(demo["attempt"])
        episode = generator.run(meta.root_seed, meta.split, index, attempt)
    finally:
        generator.close()
    # padded as the file pads it: a run of another primitive order differs in the padding too
    states = pad_ticks(episode.states, meta.num_ticks)
    difference = float(np.max(np.abs(states - demo["states"])))
    return ReplayResult(index, attempt, difference)
