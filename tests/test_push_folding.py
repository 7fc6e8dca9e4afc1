"""Settled pushes are folded into one array of static displacements: the output matches the
dynamic sum within the stated bound, frames evaluated on their own stay bit for bit the same,
velocities do not change, and the snapshots of settled steps are released."""

import numpy as np
import pytest

import warp_kelvin as wk
from warp_kelvin.scene.timeline import Run
from warp_kelvin.sim.closed_form import PUSH_SETTLE_RADII, ClosedFormDynamics

from . import dynamic_reference as ref

BOUND = (1.0 + PUSH_SETTLE_RADII ** 2) ** -2.5  # of a push's static centre value (closed_form's docstring)


def scene(loads, *, sculpt=True, frame_end=144, precision="float64", evaluation="onset"):
    """A sphere (sculpted by a slow static grab, so each onset's snapshot differs) and dynamic step loads."""
    brushes = []
    if sculpt:
        brushes.append({"type": "kelvinlet.grab", "center": [0.5, 0.0, 0.0], "radius": 0.3,
                        "displacement": [0.0, 0.1, 0.0], "start": 0.0, "duration": frame_end / 24.0})
    brushes += [{"radius": 0.1, "evaluation": evaluation} | load for load in loads]
    return wk.Scene.from_dict({
        "scene": {"name": "push", "frame_start": 1, "frame_end": frame_end, "fps": 24.0, "substeps": 2,
                  "precision": precision},
        "mesh": [{"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 2}],
        "material": {"poisson_ratio": 0.3, "shear_modulus": 1.0, "density": 1.0},
        "brush": brushes})


def grabs(count=4, seed=1, spread=0.2, step=0.3):
    rng = np.random.default_rng(seed)
    return [{"type": "dynamic.grab", "center": [float(c) for c in rng.normal(size=3) * spread], "profile": "step",
             "displacement": [float(c) for c in rng.normal(size=3) * 0.02], "start": round(0.1 + step * k, 6)}
            for k in range(count)]


def affines(count=4, seed=2, spread=0.2, step=0.3):
    rng = np.random.default_rng(seed)
    return [{"type": "dynamic.affine", "center": [float(c) for c in rng.normal(size=3) * spread], "profile": "step",
             "gradient": (rng.normal(size=(3, 3)) * 0.1).tolist(), "start": round(0.15 + step * k, 6)}
            for k in range(count)]


MATERIAL = wk.Material(poisson_ratio=0.3, shear_modulus=1.0, density=1.0)


def static_peak(load):
    """The largest displacement of a step load's static twin (what the push settles to), sampled on
    a ball of three radii around its centre."""
    table = {k: v for k, v in load.items() if k not in ("profile", "evaluation", "start", "hold", "keys")}
    table |= {"type": load["type"].replace("dynamic.", "kelvinlet."), "radius": 0.1, "duration": 1.0}
    rng = np.random.default_rng(0)
    ball = rng.normal(size=(4000, 3))
    ball *= (rng.random(4000) ** (1 / 3) * 0.3 / np.linalg.norm(ball, axis=1))[:, None]
    points = np.vstack([ball, np.zeros((1, 3))]) + np.asarray(load["center"])
    return float(np.linalg.norm(wk.displacement(wk.brush_from_dict(table), points, material=MATERIAL),
                                axis=1).max())


def without_folding(monkeypatch):
    """Every push keeps its dynamic formula (the reference)."""
    keep = ClosedFormDynamics.__init__

    def init(self, simulator, rest, **kw):
        keep(self, simulator, rest, fold_pushes=False)

    monkeypatch.setattr(ClosedFormDynamics, "__init__", init)


def frames(scene, wanted=None, *, velocities=False):
    run = Run(scene)
    out, rates = {}, {}
    velocity = run.simulator.state(np.zeros((run.state.shape[0], 3))) if velocities else None
    for f, t, p in run.frames(wanted):
        out[f] = p.numpy().copy()
        if velocity is not None:
            run.velocity(t, velocity)
            rates[f] = velocity.numpy().copy()
    return run, out, rates


@pytest.mark.parametrize("evaluation", ["onset", "rest"])
@pytest.mark.parametrize("family", ["grab", "affine"])
def test_folded_pushes_match_the_dynamic_sum(monkeypatch, evaluation, family):
    """Every frame of a sculpted shot with four step loads, folded against every push kept dynamic
    (float64): within BOUND of the largest static displacement, and every push has been folded."""
    loads = grabs() if family == "grab" else affines()
    shot = scene(loads, evaluation=evaluation)
    run, folded, _ = frames(shot)
    dyn = run.dynamics
    assert dyn is not None and dyn._folded == len(dyn._pushes) == 4
    assert not dyn.active(shot.time_of(shot.frames[-1]))
    last_fold = max(term.retire for term in dyn._term_list(velocity=False)[0])
    after = [f for f in folded if shot.time_of(f) >= last_fold]
    assert len(after) > 10
    without_folding(monkeypatch)
    kept_run, kept, _ = frames(shot)
    assert kept_run.dynamics._folded == 0 and len(kept_run.dynamics.active(shot.time_of(shot.frames[-1]))) == 4
    peaks = sum(static_peak(load) for load in loads)  # each push's residual is bounded by its own peak
    worst = max(np.abs(folded[f] - kept[f]).max() for f in folded)
    assert peaks > 1e-2
    assert worst <= BOUND * peaks
    assert worst > 0  # the folded frames really come from the static fields


@pytest.mark.parametrize("family", ["grab", "affine"])
def test_a_folded_push_against_the_mpmath_push(family):
    """One push at the rest pose, after its fold: the output's displacement against the papers' closed
    form of the push at that time (60-digit mpmath), within BOUND of the static peak."""
    load = (grabs(1) if family == "grab" else affines(1))[0] | {"center": [0.1, 0.0, 0.0]}
    shot = scene([load], sculpt=False, frame_end=110, evaluation="rest")
    run, out, _ = frames(shot)
    term = run.dynamics._term_list(velocity=False)[0][0]
    assert run.dynamics._folded == 1 and term.retire < shot.time_of(100)
    rest = shot.rest_points()
    centre = np.asarray(term.record.center)
    pick = np.argsort(np.linalg.norm(rest - centre, axis=1))[::23]
    f = 105
    t = shot.time_of(f) - term.onset
    eps = 0.1
    peak = static_peak(load)
    for i in pick:
        r = rest[i] - centre
        if family == "grab":
            push = ref.grab("push", r, term.record.vector, t, eps, 1.0, 0.3, 1.0)
        else:
            push = ref.affine("push", r, term.record.matrix, t, eps, 1.0, 0.3, 1.0)
        assert np.linalg.norm(out[f][i] - rest[i] - push) <= BOUND * peak


def test_float32_run_folds_within_its_rounding(monkeypatch):
    """At float32 the settled array is summed in float64 and rounded once: the frames differ from the
    dynamic sum by the output's own rounding."""
    shot = scene(grabs() + affines(), precision="float32")
    _, folded, _ = frames(shot)
    without_folding(monkeypatch)
    _, kept, _ = frames(shot)
    scale = max(np.abs(p).max() for p in kept.values())
    worst = max(np.abs(folded[f].astype(np.float64) - kept[f]).max() for f in kept)
    assert worst <= 4 * np.finfo(np.float32).eps * scale


def closed_shot(count=24, frame_end=240):
    """Every brush closed-form (frames can be evaluated alone): steps, holds and keys at onsets over the
    shot, centres spread so that a later push can settle before an earlier one."""
    rng = np.random.default_rng(7)
    loads = []
    for k in range(count):
        load = {"center": [float(c) for c in rng.uniform(-0.5, 0.5, 3)], "start": round(0.1 + k * 0.3, 6)}
        if k % 3 == 2:
            load |= {"type": "dynamic.affine", "gradient": (rng.normal(size=(3, 3)) * 0.1).tolist()}
        else:
            load |= {"type": "dynamic.grab", "displacement": [float(c) for c in rng.normal(size=3) * 0.02]}
        load |= [{"profile": "step"}, {"profile": "hold", "hold": 0.5},
                 {"profile": "keys", "keys": [[0.0, 1.0], [0.2, -0.5], [0.4, 0.25]]}][k % 3]
        loads.append(load)
    return scene(loads, sculpt=False, frame_end=frame_end)


def test_fold_times_are_a_prefix_in_onset_order():
    """A push folds once it and every earlier push have settled: fold times never decrease in onset
    order, and some push settles before an earlier one (so the order matters)."""
    run = frames(closed_shot())[0]
    dyn = run.dynamics
    terms = dyn._term_list(velocity=False)[0]
    pushes = [terms[k] for k in dyn._pushes]
    folds = [term.retire for term in pushes]
    assert folds == sorted(folds)
    settles = [dyn._retire(term) for term in pushes]
    assert any(b < a for a, b in zip(settles, settles[1:]))
    assert all(f >= s for f, s in zip(folds, settles))


def test_frames_evaluated_alone_are_bitwise_the_same(monkeypatch):
    """Frames 200–215 alone against frames 1–215 in order: bit for bit, with pushes folded in both."""
    shot = closed_shot()
    run, whole, _ = frames(shot, range(1, 216))
    assert run.closed_form and run.dynamics._folded > 10
    alone_run, alone, _ = frames(shot, range(200, 216))
    assert alone_run.dynamics._folded == run.dynamics._folded
    for f in alone:
        assert alone[f].tobytes() == whole[f].tobytes()
    # the same with nothing released (every snapshot kept)
    monkeypatch.setattr(ClosedFormDynamics, "_release", lambda self, *args: None)
    monkeypatch.setattr(ClosedFormDynamics, "_settled", lambda self, *args: False)
    kept = frames(shot, range(200, 216))[1]
    for f in alone:
        assert kept[f].tobytes() == alone[f].tobytes()


def test_velocities_do_not_change_and_a_settled_push_has_none(monkeypatch):
    """--velocities reads the rate terms, which the folding leaves alone: the same, bit for bit, as
    with every push kept; once every load has settled the rate is below 1e-7 of the peak rate."""
    shot = scene(grabs(3), sculpt=False, frame_end=120)
    run, folded, rates = frames(shot, velocities=True)
    assert run.dynamics._folded == 3
    without_folding(monkeypatch)
    _, _, kept = frames(shot, velocities=True)
    for f in rates:
        assert rates[f].tobytes() == kept[f].tobytes()
    peak = max(np.abs(v).max() for v in rates.values())
    assert peak > 1e-3 and np.abs(rates[shot.frames[-1]]).max() <= 1e-7 * peak


def test_snapshots_are_released_and_memory_is_one_array(monkeypatch):
    """A sculpted shot of 30 steps: by the last frame the settled onsets' snapshots are gone (with every
    push kept dynamic, all 30 are held), and the folded pushes live in one settled array."""
    shot = scene(grabs(30, seed=5, step=0.4), frame_end=336)  # a push rings for about 3.3 s
    held = []
    keep = ClosedFormDynamics.field

    def counted(self, *args, **kw):
        keep(self, *args, **kw)
        held.append(len(self._snapshots))

    monkeypatch.setattr(ClosedFormDynamics, "field", counted)
    run, _, _ = frames(shot)
    dyn = run.dynamics
    assert len(dyn.onsets) == 30
    assert dyn._folded > 15 and len(dyn._released) == dyn._folded
    assert max(held) <= 12 and len(dyn._snapshots) == 30 - dyn._folded
    assert dyn._settled_u is not None and dyn._settled_u.shape[0] == run.state.shape[0]
    without_folding(monkeypatch)
    held.clear()
    kept_run, _, _ = frames(shot)
    assert len(kept_run.dynamics._snapshots) == 30 and kept_run.dynamics._settled_u is None
    assert max(held) == 30



def anchored_shot(evaluation):
    """An onset-mode step, then an anchored step (placed at a vertex when it starts) in ``evaluation``
    mode, both settled by the last frames."""
    return wk.Scene.from_dict({
        "scene": {"name": "anchored", "frame_start": 1, "frame_end": 150, "fps": 24.0, "substeps": 2,
                  "precision": "float64"},
        "mesh": [{"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 2}],
        "material": {"poisson_ratio": 0.3, "shear_modulus": 1.0, "density": 1.0},
        "brush": [{"type": "dynamic.grab", "radius": 0.1, "evaluation": "onset", "center": [0.1, 0, 0],
                   "profile": "step", "displacement": [0.0, 0.02, 0.0], "start": 0.1},
                  {"type": "dynamic.grab", "radius": 0.1, "evaluation": evaluation,
                   "anchor": {"mesh": "ball", "vertex": 5}, "profile": "step", "displacement": [0.0, 0.0, 0.02],
                   "start": 0.2}]})


@pytest.mark.parametrize("evaluation", ["rest", "onset"])
def test_an_anchored_push_folds_only_once_placed_when_frames_are_evaluated_alone(evaluation):
    """Frames 140–150 alone: the anchored push is folded only after its brush is placed (at its start),
    and the frames are bitwise those of the whole run."""
    shot = anchored_shot(evaluation)
    whole = {f: p.numpy().copy() for f, _, p in Run(shot).frames(range(1, 151))}
    run = Run(shot)
    alone = {f: p.numpy().copy() for f, _, p in run.frames(range(140, 151))}
    assert run.dynamics._folded == 2  # both pushes settled and folded
    for f in alone:
        assert alone[f].tobytes() == whole[f].tobytes(), f


def test_an_earlier_time_after_a_fold_is_refused_not_answered_wrong():
    """The fold is kept as the run goes forward: a time before the last folded push's fold time would
    get its static field (before the push even started), so it raises instead."""
    shot = wk.Scene.from_dict({
        "scene": {"name": "late", "frame_start": 1, "frame_end": 110, "fps": 24.0, "substeps": 2,
                  "precision": "float64"},
        "mesh": [{"name": "ball", "primitive": "icosphere", "radius": 0.5, "subdivisions": 2}],
        "material": {"poisson_ratio": 0.3},
        "brush": [{"type": "dynamic.grab", "radius": 0.1, "evaluation": "rest", "center": [0.1, 0, 0],
                   "profile": "step", "displacement": [0.0, 0.02, 0.0], "start": 0.5}]})
    run = Run(shot)
    for _ in run.frames():
        pass
    assert run.dynamics._folded == 1
    import warp as wp

    out = wp.zeros_like(run.state)
    with pytest.raises(RuntimeError, match="go forward in time"):
        run.dynamics.field(run.state, shot.time_of(5), out)
    run.dynamics.field(run.state, shot.time_of(110), out)  # the last frame's time is still answered
