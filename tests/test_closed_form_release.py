"""Settled onset-mode impulses (and folded pushes) release their position snapshots: memory stays
flat in the number of past impulses, and the frames are the same, bit for bit, as with every
snapshot kept."""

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


def test_a_settled_step_releases_its_snapshot_and_keeps_its_displacement():
    """A step's velocity is a pulse, which retires; its displacement (a push) is folded into the
    settled array once settled, so its onset's snapshot is released and the push stays."""
    scene = wk.Scene.from_dict({
        "scene": {"name": "s", "frame_start": 1, "frame_end": 120, "fps": 24.0, "substeps": 2},
        "mesh": [{"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 2}],
        "material": {"poisson_ratio": 0.3, "shear_modulus": 1.0, "density": 1.0},
        "brush": [{"type": "dynamic.grab", "center": [0.0, 0.0, 0.0], "radius": 0.1, "profile": "step",
                   "displacement": [0.0, 0.0, 0.02], "start": 0.1}]})
    run = Run(scene)
    velocity = run.simulator.state(np.zeros((run.state.shape[0], 3)))
    last = None
    for _, t, points in run.frames():
        run.velocity(t, velocity)
        last = points.numpy().copy()
    assert run.dynamics is not None and 0.1 not in run.dynamics._snapshots and 0.1 in run.dynamics._released
    assert len(run.dynamics.active(scene.time_of(scene.frames[-1]), velocity=True)) == 0  # the pulse retired
    assert len(run.dynamics.active(scene.time_of(scene.frames[-1]))) == 0 and run.dynamics._folded == 1
    assert np.abs(last - scene.rest_points()).max() > 1e-3  # the push stays


def test_a_late_frame_evaluated_alone_holds_few_snapshots(monkeypatch):
    """--frames A:B of a closed-form scene: the onsets before A are snapshotted one at a time and
    released at once where settled, instead of all being held."""
    rng = np.random.default_rng(3)
    scene = wk.Scene.from_dict({
        "scene": {"name": "shot", "frame_start": 1, "frame_end": 240, "fps": 24.0, "substeps": 2},
        "mesh": [{"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 2}],
        "material": {"poisson_ratio": 0.3, "shear_modulus": 1.0, "density": 1.0},
        "brush": [{"type": "dynamic.grab", "center": [float(c) for c in rng.normal(size=3) * 0.2],
                   "radius": 0.1, "profile": "impulse", "displacement": [0.0, 0.0, 0.02],
                   "start": round(0.1 + k * 9.0 / 40, 6)} for k in range(40)]})
    peak = [0]
    keep = ClosedFormDynamics.snapshot

    def counted(self, t, state, **kw):
        keep(self, t, state, **kw)
        peak[0] = max(peak[0], len(self._snapshots))

    monkeypatch.setattr(ClosedFormDynamics, "snapshot", counted)
    run = Run(scene)
    assert run.closed_form
    alone = {f: p.numpy().copy() for f, _, p in run.frames(range(230, 241))}
    assert peak[0] < 20  # of 40 onsets
    monkeypatch.setattr(ClosedFormDynamics, "_release", lambda self, *args: None)
    monkeypatch.setattr(ClosedFormDynamics, "_settled", lambda self, *args: False)
    whole = {f: p.numpy().copy() for f, _, p in Run(scene).frames(range(230, 241))}
    for f in alone:
        assert alone[f].tobytes() == whole[f].tobytes()
