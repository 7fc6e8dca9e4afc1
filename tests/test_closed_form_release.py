"""Settled onset-mode impulses release their position snapshots: memory stays flat in the number of
past impulses, and the frames are the same, bit for bit, as with every snapshot kept."""

import numpy as np

import warp_kelvin as wk
from warp_kelvin.scene.timeline import Run
from warp_kelvin.sim.closed_form import ClosedFormDynamics


def long_shot(count=40, frame_end=240):
    """A sphere dragged by a slow grab (so each onset's snapshot differs) and ``count`` impulses."""
    rng = np.random.default_rng(3)
    brushes = [{"type": "kelvinlet.grab", "center": [0.5, 0.0, 0.0], "radius": 0.3, "displacement": [0.0, 0.1, 0.0],
                "start": 0.0, "duration": frame_end / 24.0}]
    for k in range(count):
        brushes.append({"type": "dynamic.grab", "center": [float(c) for c in rng.normal(size=3) * 0.2],
                        "radius": 0.1, "profile": "impulse", "displacement": [0.0, 0.0, 0.02],
                        "start": round(0.1 + k * (frame_end / 24.0 - 1.0) / count, 6)})
    return wk.Scene.from_dict({
        "scene": {"name": "shot", "frame_start": 1, "frame_end": frame_end, "fps": 24.0, "substeps": 2},
        "mesh": [{"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 2}],
        "material": {"poisson_ratio": 0.3, "shear_modulus": 1.0, "density": 1.0},
        "brush": brushes})


def frames(scene):
    run = Run(scene)
    out = {f: p.numpy().copy() for f, _, p in run.frames()}
    return run, out


def test_settled_onsets_release_their_snapshots_and_the_frames_do_not_change(monkeypatch):
    scene = long_shot()
    run, released = frames(scene)
    dyn = run.dynamics
    assert dyn is not None
    onsets = dyn.onsets
    assert len(onsets) == 40
    # every onset has been snapshotted; most have been released again by the last frame
    assert len(dyn._released) + len(dyn._snapshots) == len(onsets)
    assert len(dyn._snapshots) < len(onsets) / 4
    last = scene.time_of(scene.frames[-1])
    for onset in dyn._released:  # only onsets whose every term had retired
        assert all(term.retire <= last for term in dyn._term_list(velocity=False)[0] if term.onset == onset)
    monkeypatch.setattr(ClosedFormDynamics, "_release", lambda self, *args: None)
    kept_run, kept = frames(scene)
    assert len(kept_run.dynamics._snapshots) == len(onsets)
    for f in kept:
        assert kept[f].tobytes() == released[f].tobytes()
    assert np.abs(kept[scene.frames[-1]] - kept[scene.frames[0]]).max() > 1e-3
