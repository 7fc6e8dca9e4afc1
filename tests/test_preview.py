"""Off-screen preview: screenshots, movies, the interactive bindings, the figures."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyvista", reason="the preview extra is not installed")

import warp_kelvin as wk  # noqa: E402
from warp_kelvin.apps.cli import main  # noqa: E402
from warp_kelvin.io.preview import Player, SceneFrames, USDFrames  # noqa: E402

from .helpers import write_scene  # noqa: E402

SCENE = {"scene": {"fps": 24.0, "frame_end": 8, "substeps": 2},
         "mesh": [{"name": "bar", "primitive": "box", "size": [1.0, 0.25, 0.25], "resolution": [16, 4, 4]}],
         "material": {"poisson_ratio": 0.5},
         "brush": [{"type": "kelvinlet.twist", "center": [0.25, 0, 0], "radius": 0.2, "axis": [1, 0, 0],
                    "angle": 1.2, "duration": 0.3}]}


def image(path):
    import imageio.v3 as iio

    return iio.imread(path)


def test_screenshot_has_the_size_is_not_blank_and_changes_with_the_frame(tmp_path, capsys):
    scene = write_scene(tmp_path / "bar.toml", SCENE)
    shots = []
    for frame in (1, 8):
        out = tmp_path / f"f{frame}.png"
        assert main(["preview", str(scene), "--screenshot", str(out), "--frame", str(frame),
                     "--window-size", "320", "240"]) == 0
        shots.append(image(out))
    for shot in shots:
        assert shot.shape[:2] == (240, 320)
        assert shot.std() > 10  # not a blank frame
    assert np.abs(shots[0].astype(int) - shots[1].astype(int)).mean() > 0.5


def test_volume_colour_map_renders(tmp_path):
    scene = write_scene(tmp_path / "bar.toml", SCENE)
    out = tmp_path / "v.png"
    assert main(["preview", str(scene), "--screenshot", str(out), "--quantity", "volume",
                 "--window-size", "256", "192"]) == 0
    assert image(out).shape[:2] == (192, 256)


def test_volume_probes_measure_the_flow_jacobian():
    """ν = ½ twist with RK4: det ∂x/∂X stays 1; the probes are differences of the simulated flow."""
    source = SceneFrames(wk.Scene.from_dict(SCENE), probes=True)
    _, meshes = source.get(8)
    points, volume, reference = meshes["bar"]
    assert np.abs(volume - 1).max() < 1e-3 and reference is None  # a still mesh: the rest pose


def test_animated_input_is_coloured_by_the_brushes_displacement_only():
    """On keyed input the colours are |P − A(t)|, not the motion: the same as the still scene's."""
    keyed = {**SCENE, "mesh": [{**SCENE["mesh"][0], "keys": {"translate": [[1, 0, 0, 0], [8, 2.0, 0, 0]]}}]}
    moving, still = SceneFrames(wk.Scene.from_dict(keyed)), SceneFrames(wk.Scene.from_dict(SCENE))
    points, _, reference = moving.get(8)[1]["bar"]
    still_points = still.get(8)[1]["bar"][0]
    rest = wk.Scene.from_dict(SCENE).rest_points()
    assert np.allclose(reference - rest, [2.0, 0, 0], atol=1e-6)
    d_moving = np.linalg.norm(points - reference, axis=1)
    assert np.allclose(d_moving, np.linalg.norm(still_points - rest, axis=1), atol=1e-5)
    player = Player(moving, off_screen=True, window_size=(200, 160))
    player.show_frame(8)
    shown = np.asarray(player.view.meshes["bar"].point_data["displacement"])
    assert np.allclose(shown, d_moving, atol=1e-5)


def test_gif_has_one_frame_per_scene_frame(tmp_path):
    import imageio.v3 as iio

    scene = write_scene(tmp_path / "bar.toml", SCENE)
    out = tmp_path / "bar.gif"
    assert main(["preview", str(scene), "--movie", str(out), "--window-size", "160", "128"]) == 0
    assert iio.improps(out, index=None).shape[0] == 8


def test_baked_usd_plays_back(tmp_path):
    scene = wk.Scene.from_dict(SCENE)
    wk.bake(scene, tmp_path / "bar.usdc")
    source = USDFrames(tmp_path / "bar.usdc")
    assert source.frames == list(range(1, 9))
    _, meshes = source.get(8)
    np.testing.assert_allclose(meshes["bar"][0], list(wk.simulate(scene))[-1][2], atol=1e-6)
    out = tmp_path / "usd.png"
    assert main(["preview", str(tmp_path / "bar.usdc"), "--screenshot", str(out), "--window-size", "200", "160"]) == 0


def test_interactive_bindings_and_slider_exist_without_a_display():
    player = Player(SceneFrames(wk.Scene.from_dict(SCENE)), off_screen=True, window_size=(200, 160)).bind()
    pl = player.view.plotter
    assert {"space", "Right", "Left"} <= set(pl.iren._key_press_event_callbacks)
    sliders = pl.widgets.slider_widgets if hasattr(pl, "widgets") else pl.slider_widgets  # pyvista ≥ 0.47 : older
    assert player.slider is not None and len(sliders) == 1
    keys = pl.iren._key_press_event_callbacks

    def press(key):
        for callback in keys[key]:
            callback()

    player.show_frame(1)
    press("Right")
    assert player.index == 1
    press("space")
    player._tick()
    assert player.playing and player.index == 2  # a timer tick while playing advances one frame
    press("Left")
    assert player.index == 1
    assert player.slider.GetRepresentation().GetValue() == 2  # the slider follows the frame
    player.view.close()


def test_bad_frame_is_an_input_error(tmp_path, capsys):
    scene = write_scene(tmp_path / "bar.toml", SCENE)
    assert main(["preview", str(scene), "--screenshot", str(tmp_path / "x.png"), "--frame", "99"]) == 2
    assert "--frame" in capsys.readouterr().err and not (tmp_path / "x.png").exists()


def test_committed_figures_are_small():
    gallery = Path(__file__).parent.parent / "gallery"
    names = {p.stem for p in gallery.glob("*.png")}
    # fit_bunny.png comes from tools/fit_bunny.py (the fit's README picture), the rest from `warp-kelvin figures`
    assert names == {"grab_comparison", "twist_volume", "convergence", "volume_drift", "dynamic_wave", "fit_bunny"}
    assert all(p.stat().st_size < 300 * 1024 for p in gallery.glob("*.png"))


def test_figures_command_writes_a_plot(tmp_path, capsys):
    assert main(["figures", str(tmp_path), "--only", "convergence"]) == 0
    assert (tmp_path / "convergence.png").stat().st_size > 10_000


LIFT = {"scene": {"fps": 12.0, "frame_end": 13, "substeps": 2},
        "mesh": [{"name": "sheet", "primitive": "plane", "size": [1.0, 1.0], "resolution": [12, 12]}],
        "material": {"poisson_ratio": 0.45},
        "brush": [{"type": "kelvinlet.grab", "name": "lift", "center": [0.0, 0.0, 0.0], "radius": 0.3,
                   "displacement": [0.0, 1.5, 0.0], "duration": 1.0, "pins": [[0.45, 0.0, 0.45]]},
                  {"type": "classic.grab", "name": "tug", "anchor": {"mesh": "sheet", "vertex": 3}, "radius": 0.2,
                   "displacement": [0.0, 0.0, -0.3], "start": 0.25, "duration": 0.5}]}


def _display_coordinates(plotter, points):
    """(N, 2) pixel coordinates of world points through the plotter's camera (VTK's own projection)."""
    renderer = plotter.renderer
    out = []
    for p in points:
        renderer.SetWorldPoint(*p, 1.0)
        renderer.WorldToDisplay()
        out.append(renderer.GetDisplayPoint()[:2])
    return np.array(out)


def test_camera_frames_every_frame_left_of_the_colour_bar():
    """A lift of 1.5 on a unit sheet: the deformed sheet leaves a rest-pose framing; framed on all frames
    it stays inside the window and left of the colour bar in every frame."""
    scene = wk.Scene.from_dict(LIFT)
    player = Player(SceneFrames(scene), off_screen=True, window_size=(400, 300))
    player.show_frame(1)
    bar_left = player.view.scalar_bar.GetPositionCoordinate().GetComputedDisplayValue(player.view.plotter.renderer)[0]
    for _, _, points in wk.simulate(scene):
        xy = _display_coordinates(player.view.plotter, points)
        assert xy[:, 0].min() >= 0 and xy[:, 1].min() >= 0 and xy[:, 1].max() <= 300
        assert xy[:, 0].max() < bar_left
    player.view.close()


def test_markers_follow_the_stroke_and_the_anchor_and_pins_are_marked():
    scene = wk.Scene.from_dict(LIFT)
    source = SceneFrames(scene)
    frames = list(wk.simulate(scene))
    for frame, t, points in frames:
        markers = source.markers(frame)
        lift = np.array([0.0, 1.5 * min(t, 1.0), 0.0])  # the stroke's centre, by hand
        np.testing.assert_allclose(markers["brushes"][0], lift, atol=1e-12)
        np.testing.assert_allclose(markers["brushes"][1], points[3], atol=1e-6)  # the anchor vertex
        np.testing.assert_allclose(markers["pins"], [[0.45, 0.0, 0.45]])
    player = Player(source, off_screen=True, window_size=(200, 160))
    player.show_frame(7)
    drawn = player.view.marker_points
    np.testing.assert_allclose(drawn["brushes"].points, source.markers(7)["brushes"], atol=1e-6)
    assert drawn["pins"].n_points == 1
    player.view.close()


def test_gif_and_mp4_play_at_the_scene_fps(tmp_path, capsys):
    import imageio.v3 as iio
    from PIL import Image

    scene = write_scene(tmp_path / "bar.toml", SCENE | {"scene": {**SCENE["scene"], "fps": 20.0}})
    assert main(["preview", str(scene), "--movie", str(tmp_path / "bar.gif"), "--window-size", "160", "128"]) == 0
    with Image.open(tmp_path / "bar.gif") as gif:
        assert gif.info["duration"] == 50  # ms: 20 fps
    assert main(["preview", str(scene), "--movie", str(tmp_path / "bar.mp4"), "--window-size", "160", "128"]) == 0
    assert iio.immeta(tmp_path / "bar.mp4")["fps"] == pytest.approx(20.0)
    out = capsys.readouterr().out
    assert f"wrote {tmp_path / 'bar.gif'} (8 frames at 20 fps)" in out


def test_screenshot_prints_what_it_wrote(tmp_path, capsys):
    scene = write_scene(tmp_path / "bar.toml", SCENE)
    out = tmp_path / "shot.png"
    assert main(["preview", str(scene), "--screenshot", str(out), "--window-size", "200", "160"]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out} (200×160, frame 8)"


def test_colour_bar_title_has_no_vtk_column_separator():
    """VTK drops "|" (its column separator) from text: the title must not contain one."""
    player = Player(SceneFrames(wk.Scene.from_dict(SCENE)), off_screen=True, window_size=(200, 160))
    title = player.view.scalar_bar.GetTitle()
    assert "|" not in title and "∣x − X∣" in title
    player.view.close()


def test_markers_ride_with_animated_input():
    """A brush centre on a keyed mesh is drawn where the mesh has carried it."""
    keyed = {**SCENE, "mesh": [{**SCENE["mesh"][0], "keys": {"translate": [[1, 0, 0, 0], [8, 2.0, 0, 0]],
                                                             "rotate": [[1, 0, 0, 0], [8, 0, 90, 0]],
                                                             "interpolation": "linear"}}]}
    source = SceneFrames(wk.Scene.from_dict(keyed))
    centre = np.asarray(SCENE["brush"][0]["center"], float)
    drawn = source.markers(8)["brushes"][0]
    rotated = np.array([centre[2], centre[1], -centre[0]])  # rotateY by 90°: (x, y, z) -> (z, y, −x)
    assert np.allclose(drawn, rotated + [2.0, 0, 0], atol=1e-6)  # pivot: the bar's centre, the origin
