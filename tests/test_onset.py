"""The default dynamic evaluation, ``onset``: each load term in closed form at the positions the mesh
has at the term's onset, added to the simulated positions."""

import numpy as np
import pytest

import warp_kelvin as wk

from .test_dynamic import bar_scene

IMPULSE = {"type": "dynamic.grab", "center": [-0.6, 0.15, 0.0], "radius": 0.2, "displacement": [0.0, 0.15, 0.0],
           "profile": "impulse"}


def frames_of(scene):
    return {frame: (t, points) for frame, t, points in wk.simulate(scene)}


def test_the_default_evaluation_is_onset():
    assert wk.brush_from_dict(IMPULSE).evaluation == "onset"


@pytest.mark.parametrize("profile", [{"profile": "impulse"}, {"profile": "hold", "hold": 0.3},
                                     {"profile": "keys", "keys": [[0.0, 1.0], [0.2, -0.5], [0.4, 0.0]]}])
def test_onset_equals_rest_when_nothing_moved_the_mesh_before(profile):
    brush = {**IMPULSE, **profile, "start": 0.125}
    onset = frames_of(wk.Scene.from_dict(bar_scene(brush)))
    rest = frames_of(wk.Scene.from_dict(bar_scene({**brush, "evaluation": "rest"})))
    for frame, (_, points) in onset.items():
        np.testing.assert_allclose(points, rest[frame][1], rtol=0, atol=1e-12)


def test_onset_after_a_sculpt_is_the_closed_form_at_the_sculpted_positions():
    """A static stroke runs over [0, 0.5] s; an impulse starts at 0.25 s (mid-stroke) and a second at
    0.75 s (after it). Each is the closed form at the positions the stroke had reached by its onset,
    added to the positions the stroke produces."""
    stroke = {"type": "kelvinlet.grab", "center": [0.5, 0.0, 0.0], "radius": 0.3, "displacement": [0.0, 0.2, 0.0],
              "duration": 0.5}
    early = {**IMPULSE, "start": 0.25}
    late = {**IMPULSE, "center": [0.2, 0.0, 0.0], "displacement": [0.0, 0.0, 0.1], "start": 0.75}
    sculpt_only = frames_of(wk.Scene.from_dict(bar_scene(stroke)))
    scene = wk.Scene.from_dict(bar_scene([stroke, early, late]) | {"brush": [stroke, early, late]})
    both = frames_of(scene)
    fps = 24.0
    at = {name: sculpt_only[int(round(b["start"] * fps)) + 1][1] for name, b in (("early", early), ("late", late))}
    X = scene.rest_points()
    assert np.abs(at["late"] - X).max() > 0.1  # the stroke really moved the mesh before the onsets
    assert np.abs(at["late"] - at["early"]).max() > 0.05  # and between them
    material = scene.material
    for frame, (t, points) in both.items():
        expected = sculpt_only[frame][1].copy()
        expected += wk.displacement([scene.brushes[1]], at["early"], material=material, time=t)
        expected += wk.displacement([scene.brushes[2]], at["late"], material=material, time=t)
        np.testing.assert_allclose(points, expected, rtol=0, atol=1e-12)


def _return_ratio(scene):
    """(peak, final) of max |x − x(frame_start)| over the frames."""
    frames = frames_of(scene)
    first = frames[min(frames)][1]
    travel = [np.linalg.norm(points - first, axis=1).max() for _, points in frames.values()]
    return max(travel), travel[-1]


def test_an_impulse_on_a_bar_comes_back_to_rest():
    peak, final = _return_ratio(wk.Scene.from_dict(bar_scene(IMPULSE, frames=96, substeps=2)))
    assert peak > 0.1  # frames sample the 0.15 peak (at about 0.07 s) only roughly
    assert final <= 0.01 * peak
    print(f"bar: peak {peak:.4f}, final {final:.2e}")


def test_an_ear_flick_on_the_bunny_comes_back_to_rest():
    d = {"scene": {"fps": 24.0, "frame_end": 96, "substeps": 1},
         "mesh": [{"name": "bunny", "path": "warp:examples/assets/bunny.usd"}],
         "material": {"poisson_ratio": 0.4}}
    tip = int(np.argmax(wk.Scene.from_dict(d).rest_points()[:, 1]))  # the highest vertex: an ear tip
    flick = {"type": "dynamic.grab", "anchor": {"mesh": "bunny", "vertex": tip}, "radius": 0.2,
             "displacement": [0.15, 0.0, 0.0], "profile": "impulse", "start": 0.1}
    peak, final = _return_ratio(wk.Scene.from_dict(d | {"brush": [flick]}))
    assert peak > 0.1
    assert final <= 0.01 * peak
    print(f"bunny ear: peak {peak:.4f}, final {final:.2e}")


@pytest.mark.parametrize("evaluation", ["onset", "rest", "advected"])
def test_an_anchored_dynamic_brush_starting_later_bakes(evaluation, tmp_path):
    """The anchor resolves at the start (no crash when the event starts after the first frame): the
    centre is the anchored vertex's position then."""
    stroke = {"type": "kelvinlet.grab", "center": [-0.9, 0.0, 0.0], "radius": 0.3, "displacement": [0.0, 0.2, 0.0],
              "duration": 0.25}
    scene_dict = bar_scene(stroke, frames=12)
    scene = wk.Scene.from_dict(scene_dict)
    vertex = int(np.argmin(np.linalg.norm(scene.rest_points() - [-0.9, 0.15, 0.0], axis=1)))
    poke = {"type": "dynamic.grab", "anchor": {"mesh": "bar", "vertex": vertex}, "radius": 0.2,
            "displacement": [0.0, 0.05, 0.0], "profile": "step", "evaluation": evaluation, "start": 0.3}
    summary = wk.bake(wk.Scene.from_dict(scene_dict | {"brush": [stroke, poke]}), tmp_path / "poke.usdc")
    assert summary["frames"] == [1, 12]
    sculpted = frames_of(scene)[9][1]  # frame 9 is t = 1/3 s, after the stroke ended at 0.25 s
    run = wk.Scene.from_dict(scene_dict | {"brush": [stroke, poke]})
    from warp_kelvin.scene.timeline import Run

    frames = Run(run)
    for _ in frames:
        pass
    centre = np.asarray(frames.simulator.events.brushes[1].center)
    np.testing.assert_allclose(centre, sculpted[vertex], rtol=0, atol=1e-12)


def test_check_warns_when_advected_carries_a_large_load(tmp_path, capsys):
    from warp_kelvin.apps.cli import main

    from .helpers import write_scene

    for displacement, warned in ((0.04, False), (0.06, True)):
        brush = {**IMPULSE, "displacement": [0.0, displacement, 0.0], "evaluation": "advected"}
        path = write_scene(tmp_path / "poke.toml", bar_scene(brush))
        assert main(["check", str(path)]) == 0
        out = capsys.readouterr().out
        assert ("warning: brush 0" in out and "quarter of the radius" in out) == warned, out
    path = write_scene(tmp_path / "poke.toml", bar_scene({**IMPULSE, "displacement": [0.0, 0.06, 0.0]}))
    assert main(["check", str(path)]) == 0
    assert "warning" not in capsys.readouterr().out  # onset (the default) is exact at any load


def test_advance_stops_at_any_time_once_each_with_the_state_then():
    """Stops that are not breakpoints cut the steps there; duplicates are reported once."""
    grab = wk.KelvinletGrab(center=(0, 0, 0), radius=0.3, displacement=(0, 0.2, 0))
    pts = np.random.default_rng(4).normal(scale=0.3, size=(50, 3))
    seen = []
    model = wk.BrushModel([grab], material=wk.Material(), vertex_count=len(pts))
    with wk.Simulator(model, precision="float64") as sim:
        state, scratch = sim.state(pts), sim.state(pts)
        sim.advance(state, scratch, 0.0, 1.0, steps=4, stops=[0.3, 0.3, 0.7],
                    on_stop=lambda t, s: seen.append((t, s.numpy().copy())))
    assert [t for t, _ in seen] == [0.3, 0.7]
    expected, x = {}, pts
    for a, b in ((0.0, 0.25), (0.25, 0.3), (0.3, 0.5), (0.5, 0.7)):  # the cut steps, taken one by one
        x = wk.integrate(grab, x, material=wk.Material(), t0=a, t1=b, steps=1)
        expected[b] = x
    for t, points in seen:
        np.testing.assert_allclose(points, expected[t], rtol=0, atol=1e-12)


@pytest.mark.parametrize("profile", [{"profile": "hold", "hold": 0.1},
                                     {"profile": "keys", "keys": [[0.0, 1.0], [0.05, -0.5], [0.1, 0.0]]}])
def test_held_and_keyed_loads_starting_between_frames_after_a_sculpt(profile):
    """Onsets between frames (the simulation stops there for the snapshot), after a stroke: every term
    is the closed form at the sculpted shape, added to it."""
    stroke = {"type": "kelvinlet.grab", "center": [0.5, 0.0, 0.0], "radius": 0.3, "displacement": [0.0, 0.2, 0.0],
              "duration": 0.25}
    poke = {**IMPULSE, **profile, "start": 0.2637}
    sculpt_only = frames_of(wk.Scene.from_dict(bar_scene(stroke)))
    scene = wk.Scene.from_dict(bar_scene(stroke) | {"brush": [stroke, poke]})
    sculpted = sculpt_only[max(sculpt_only)][1]  # the stroke ended at 0.25 s: the shape from then on
    for t, points in frames_of(scene).values():
        if t < 0.25:
            continue
        expected = sculpted + wk.displacement([scene.brushes[1]], sculpted, material=scene.material, time=t)
        np.testing.assert_allclose(points, expected, rtol=0, atol=1e-12)
