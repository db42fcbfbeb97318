"""The animation export opened in Blender (Debian's 3.4, headless): what it plays is ``frame``.

Blender's own glTF importer reads the GLB; ``blender_replay.py`` evaluates the scene at each
time (shape keys and node animation applied) and writes the visible vertices back.
"""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from core.animation import animate, frame_times
from core.frames import frame_at
from test_animation import _moving_sphere

pytestmark = pytest.mark.needs("blender")
REPLAY = Path(__file__).with_name("blender_replay.py")


def _played(glb: bytes, times: np.ndarray, tmp_path: Path) -> dict:
    path, out = tmp_path / "motion.glb", tmp_path / "shown.json"
    path.write_bytes(glb)
    subprocess.run(["blender", "--background", "--factory-startup", "--python", str(REPLAY),
                    "--", str(path), str(out), *map(str, times)],
                   check=True, capture_output=True, timeout=120)
    return json.loads(out.read_text())


def test_blender_plays_the_advected_frames_and_interpolates_between_them(tmp_path):
    model = _moving_sphere()
    times = frame_times(0.0, 2.5, 4, 100)               # into the extrapolation, too
    between = times[:-1] + 0.5 / 4                       # halfway between frames
    played = _played(animate(model, times, "advected", source_keyframe=0).glb,
                     np.concatenate([times, between]) - times[0], tmp_path)
    assert played["shape_keys"] == {"shape": len(times)}            # the basis and 10 targets
    (frame_range,) = played["actions"].values()
    assert frame_range == pytest.approx([0.0, (times[-1] - times[0]) * played["fps"]])
    frames = [frame_at(model, t, "advected", source_keyframe=0).vertices for t in times]
    shown = [np.array(v) for s in played["shown"] for v in s.values()]
    assert len(shown) == len(times) + len(between)      # one object shown at every time
    for got, want in zip(shown, frames + [(a + b) / 2 for a, b in zip(frames, frames[1:])]):
        np.testing.assert_allclose(got, want, atol=1e-5)
    assert np.ptp([s.mean(0)[0] for s in shown]) == pytest.approx(0.3, abs=1e-4)  # it moves


def test_blender_shows_one_implicit_mesh_per_frame_in_turn(tmp_path):
    model = _moving_sphere()
    times = frame_times(0.0, 2.0, 2, 100)
    played = _played(animate(model, times, "mesh", resolution=32).glb, times - times[0],
                     tmp_path)
    assert len(played["actions"]) == len(times)           # one node animation per frame
    for t, visible in zip(times, played["shown"]):
        (got,) = visible.values()
        np.testing.assert_allclose(got, frame_at(model, t, "mesh", resolution=32).vertices,
                                   atol=1e-5)
