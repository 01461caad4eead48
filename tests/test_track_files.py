"""Readers of the F1TENTH racetracks format: known answers and every error path."""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from f1tenth_h2h.errors import TrackError, TrackFormatError, TrackNotFoundError
from f1tenth_h2h.track.files import (
    MapMeta,
    load_track_dir,
    read_centerline_csv,
    read_map_image,
    read_map_yaml,
    read_raceline_csv,
    write_track_dir,
)

GOOD_YAML = (
    "image: T_map.png\nresolution: 0.08089\n"
    "origin: [-21.25772567260448,-70.80398789934522, 0.000000]\n"
    "negate: 0\noccupied_thresh: 0.45\nfree_thresh: 0.196\n"
)
PAPER = os.environ.get("F1TENTH_H2H_TRACKS")


def circle_points(radius: float = 5.0, n: int = 60) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def write_circle_track(folder: Path, widths=(1.1, 1.1), raceline: bool = True) -> Path:
    """A 5 m-radius ring track written by hand in the file format (map drawn in numpy)."""
    folder.mkdir(parents=True)
    name = folder.name
    res, half = 0.1, 80
    c = (np.arange(2 * half) - half + 0.5) * res
    r = np.hypot(*np.meshgrid(c, c))
    free = (r > 5.0 - widths[1] - 0.1) & (r < 5.0 + widths[0] + 0.1)
    Image.fromarray(np.where(np.flipud(free), 254, 0).astype(np.uint8)).save(folder / f"{name}_map.png")
    write(folder / f"{name}_map.yaml", f"image: {name}_map.png\nresolution: {res}\norigin: [{-half * res}, {-half * res}, 0.0]\n")
    xy = circle_points()
    rows = [f"{x}, {y}, {widths[0]}, {widths[1]}" for x, y in xy]
    write(folder / f"{name}_centerline.csv", "# x_m, y_m, w_tr_right_m, w_tr_left_m\n" + "\n".join(rows) + "\n")
    if raceline:
        write(
            folder / f"{name}_raceline.csv",
            "# 1234\n# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2\n"
            "0.0; 5.0; 0.0; 1.5707963; 0.2; 3.0; 0.0\n0.1; 4.999; 0.1; 1.59; 0.2; 3.0; 0.0\n",
        )
    return folder


# --- map YAML --------------------------------------------------------------------------
def test_read_map_yaml_fields(tmp_path):
    meta = read_map_yaml(write(tmp_path / "T_map.yaml", GOOD_YAML))
    assert isinstance(meta, MapMeta)
    assert meta.image == (tmp_path / "T_map.png").resolve()
    assert meta.resolution == 0.08089
    assert meta.origin == (-21.25772567260448, -70.80398789934522, 0.0)
    assert (meta.negate, meta.occupied_thresh, meta.free_thresh) == (False, 0.45, 0.196)


def test_read_map_yaml_defaults(tmp_path):
    meta = read_map_yaml(write(tmp_path / "m.yaml", "image: a.png\nresolution: 0.05\norigin: [1, 2]\n"))
    assert meta.origin == (1.0, 2.0, 0.0)
    assert (meta.negate, meta.occupied_thresh, meta.free_thresh) == (False, 0.65, 0.196)


@pytest.mark.parametrize(
    "text, message",
    [
        ("resolution: 0.05\norigin: [0, 0, 0]\n", "missing required field 'image'"),
        ("image: a.png\norigin: [0, 0, 0]\n", "missing required field 'resolution'"),
        ("image: a.png\nresolution: 0.05\n", "missing required field 'origin'"),
        ("image: a.png\nresolution: fine\norigin: [0, 0, 0]\n", "field 'resolution' must be a number, got str"),
        ("image: a.png\nresolution: -0.05\norigin: [0, 0, 0]\n", "field 'resolution' must be > 0, got -0.05"),
        ("image: a.png\nresolution: .nan\norigin: [0, 0, 0]\n", "field 'resolution' must be finite"),
        ("image: a.png\nresolution: 0.05\norigin: [0]\n", "field 'origin' must be [x, y, yaw]"),
        ("image: a.png\nresolution: 0.05\norigin: [0, x, 0]\n", "field 'origin[1]' must be a number"),
        ("image: a.png\nresolution: 0.05\norigin: [0, 0, 0.3]\n", "rotated maps are not supported"),
        ("image: a.png\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 2\n", "field 'negate' must be 0 or 1"),
        ("image: a.png\nresolution: 0.05\norigin: [0,0,0]\noccupied_thresh: 1.5\n", "'occupied_thresh' must be in [0, 1]"),
        ("image: 3\nresolution: 0.05\norigin: [0, 0, 0]\n", "field 'image' must be a file name"),
        ("- just\n- a list\n", "expected a mapping of fields, got list"),
        ("image: [unclosed\n", "not valid YAML"),
    ],
)
def test_read_map_yaml_errors_name_file_and_field(tmp_path, text, message):
    path = write(tmp_path / "bad_map.yaml", text)
    with pytest.raises(TrackFormatError, match=re.escape(message)) as info:
        read_map_yaml(path)
    assert str(path) in str(info.value)


def test_missing_files_are_not_found(tmp_path):
    for reader, what in [
        (read_map_yaml, "map YAML"),
        (read_map_image, "map image"),
        (read_centerline_csv, "centerline CSV"),
        (read_raceline_csv, "raceline CSV"),
    ]:
        with pytest.raises(TrackNotFoundError, match=re.escape(f"{what} not found: {tmp_path / 'x'}")):
            reader(tmp_path / "x")


# --- map image -------------------------------------------------------------------------
def test_read_map_image_modes(tmp_path):
    grey = np.array([[0, 128], [200, 255]], dtype=np.uint8)
    Image.fromarray(grey).save(tmp_path / "g.png")
    np.testing.assert_array_equal(read_map_image(tmp_path / "g.png"), grey)
    rgb = np.zeros((1, 2, 3), dtype=np.uint8)
    rgb[0, 1] = (30, 60, 90)
    Image.fromarray(rgb).save(tmp_path / "c.png")
    np.testing.assert_array_equal(read_map_image(tmp_path / "c.png"), [[0, 60]])
    Image.fromarray(np.array([[0, 65535]], dtype=np.uint16)).save(tmp_path / "w.png")
    np.testing.assert_array_equal(read_map_image(tmp_path / "w.png"), [[0, 255]])


def test_read_map_image_unreadable(tmp_path):
    path = tmp_path / "T_map.png"
    path.write_bytes(b"definitely not a png")
    with pytest.raises(TrackFormatError, match=re.escape(f"{path}: map image unreadable")):
        read_map_image(path)


# --- CSVs ------------------------------------------------------------------------------
HEAD = "# x_m, y_m, w_tr_right_m, w_tr_left_m\n"
ROWS = "0, 0, 1.1, 1.0\n1, 0, 1.1, 1.0\n1, 1, 1.2, 1.0\n0, 1, 1.1, 0.9\n"


def test_read_centerline_csv(tmp_path):
    xy, wr, wl = read_centerline_csv(write(tmp_path / "c.csv", HEAD + ROWS + "\n"))
    np.testing.assert_array_equal(xy, [[0, 0], [1, 0], [1, 1], [0, 1]])
    np.testing.assert_array_equal(wr, [1.1, 1.1, 1.2, 1.1])
    np.testing.assert_array_equal(wl, [1.0, 1.0, 1.0, 0.9])


@pytest.mark.parametrize(
    "body, message",
    [
        (ROWS + "2, 2, 1.1\n", "line 6 has 3 columns separated by ',', expected 4 (x_m, y_m, w_tr_right_m, w_tr_left_m)"),
        (ROWS.replace("1, 1, 1.2", "1, nan, 1.2"), "line 4, column 'y_m' is nan (not finite)"),
        (ROWS.replace("1, 1, 1.2", "1, 1, wide"), "line 4, column 'w_tr_right_m': 'wide' is not a number"),
        ("0, 0, 1.1, 1.0\n1, 0, 1.1, 1.0\n1, 1, 1.1, 1.0\n", "3 centerline points, need at least 4"),
        (ROWS.replace("0, 1, 1.1, 0.9", "0, 1, 1.1, -0.9"), "column 'w_tr_left_m' must be > 0, got -0.9 at data row 4"),
        ("0;0;1.1;1.0\n", "line 2 has 1 columns separated by ','"),
    ],
)
def test_read_centerline_csv_errors(tmp_path, body, message):
    path = write(tmp_path / "T_centerline.csv", HEAD + body)
    with pytest.raises(TrackFormatError, match=re.escape(f"{path}: {message}")):
        read_centerline_csv(path)


def test_read_raceline_csv(tmp_path):
    text = "# a\n# b\n# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2\n0;1;2;3;4;5;6\n0.5;1;2;3;4;5;-6\n"
    table = read_raceline_csv(write(tmp_path / "r.csv", text))
    assert table.shape == (2, 7)
    assert table[1, 0] == 0.5 and table[1, 6] == -6


def test_read_raceline_csv_errors(tmp_path):
    path = write(tmp_path / "T_raceline.csv", "# s_m; x_m\n0, 1, 2, 3, 4, 5, 6\n")
    with pytest.raises(TrackFormatError, match=re.escape(f"{path}: line 2 has 1 columns separated by ';', expected 7")):
        read_raceline_csv(path)
    path = write(tmp_path / "T_raceline.csv", "0;1;2;3;4;5;6\n")
    with pytest.raises(TrackFormatError, match=re.escape("1 raceline rows, need at least 2")):
        read_raceline_csv(path)
    path = write(tmp_path / "T_raceline.csv", "0;1;2;3;4;5;6\n0;1;2;inf;4;5;6\n")
    with pytest.raises(TrackFormatError, match=re.escape("line 2, column 'psi_rad' is inf")):
        read_raceline_csv(path)


# --- whole folders ----------------------------------------------------------------------
def test_load_track_dir_circle(tmp_path):
    track = load_track_dir(write_circle_track(tmp_path / "Ring"))
    assert track.name == "Ring" and track.source == str((tmp_path / "Ring").resolve())
    assert track.length == pytest.approx(2 * np.pi * 5.0, rel=1e-4)
    assert track.width_left.shape == track.centerline.s.shape
    np.testing.assert_allclose(track.width_left, 1.1)
    assert track.raceline.shape == (2, 7)
    assert not track.occupancy.is_occupied(track.centerline.xy).any()
    assert track.occupancy.is_occupied(np.array([[0.0, 0.0], [7.0, 0.0]])).all()


def test_load_track_dir_interpolates_varying_widths(tmp_path):
    folder = write_circle_track(tmp_path / "Var")
    a = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    xy = circle_points()
    wr, wl = 1.0 + 0.2 * np.sin(a), 1.0 + 0.1 * np.cos(a)
    rows = [f"{x}, {y}, {r}, {l}" for (x, y), r, l in zip(xy, wr, wl)]
    write(folder / "Var_centerline.csv", HEAD + "\n".join(rows))
    track = load_track_dir(folder)
    angle = np.arctan2(track.centerline.xy[:, 1], track.centerline.xy[:, 0])
    # linear interpolation of a smooth function between points 6 degrees apart
    np.testing.assert_allclose(track.width_right, 1.0 + 0.2 * np.sin(angle), atol=2e-3)
    np.testing.assert_allclose(track.width_left, 1.0 + 0.1 * np.cos(angle), atol=2e-3)


def test_load_track_dir_raceline_optional_and_other_file_prefix(tmp_path):
    folder = write_circle_track(tmp_path / "MexicoCity", raceline=False)
    renamed = folder.rename(tmp_path / "Mexico City")  # the archive's folder has a space
    track = load_track_dir(renamed)
    assert track.raceline is None and track.name == "Mexico City"


def test_load_track_dir_missing_pieces(tmp_path):
    with pytest.raises(TrackNotFoundError, match="track folder not found"):
        load_track_dir(tmp_path / "nowhere")
    folder = write_circle_track(tmp_path / "Ring")
    (folder / "Ring_centerline.csv").unlink()
    with pytest.raises(TrackNotFoundError, match=re.escape("no centerline CSV (Ring_centerline.csv)")):
        load_track_dir(folder)
    (folder / "Ring_map.yaml").unlink()
    with pytest.raises(TrackNotFoundError, match=re.escape("no map YAML (Ring_map.yaml)")):
        load_track_dir(folder)


def test_load_track_dir_image_named_in_yaml_must_exist(tmp_path):
    folder = write_circle_track(tmp_path / "Ring")
    (folder / "Ring_map.png").unlink()
    with pytest.raises(TrackError, match=re.escape(f"map image not found: {(folder / 'Ring_map.png').resolve()}")):
        load_track_dir(folder)


def test_load_track_dir_degenerate_centerline(tmp_path):
    folder = write_circle_track(tmp_path / "Ring")
    write(folder / "Ring_centerline.csv", HEAD + "1, 1, 1, 1\n" * 5)
    with pytest.raises(TrackFormatError, match=re.escape("Ring_centerline.csv: centerline cannot be fitted")):
        load_track_dir(folder)


def test_write_track_dir_round_trip(tmp_path):
    track = load_track_dir(write_circle_track(tmp_path / "Ring"))
    out = load_track_dir(write_track_dir(track, tmp_path / "copy" / "Ring2"))
    np.testing.assert_array_equal(out.occupancy.occupied, track.occupancy.occupied)
    assert out.occupancy.origin == track.occupancy.origin
    np.testing.assert_allclose(out.centerline.xy, track.centerline.xy, atol=1e-6)
    np.testing.assert_allclose(out.raceline, track.raceline, atol=1e-7)
    with pytest.raises(TrackFormatError, match="not a portable file name"):
        write_track_dir(track, tmp_path / "x", name="procedural:3")


@pytest.mark.paper_tracks
@pytest.mark.parametrize("name, length", [("Austin", 421.1), ("Hockenheim", 359.9), ("MoscowRaceway", 322.8), ("Nuerburgring", 446.2)])
def test_paper_tracks_load(name, length):
    track = load_track_dir(Path(PAPER) / name)
    assert track.length == pytest.approx(length, abs=0.1)
    assert track.occupancy.shape == (2000, 2000)
    assert track.raceline is not None and track.raceline.shape[1] == 7
    np.testing.assert_allclose(track.width_left, 1.1)
    # the centerline runs inside the walls, about half a width from them
    assert not track.occupancy.is_occupied(track.centerline.xy).any()
    assert 0.9 < track.occupancy.distance_at(track.centerline.xy).min() < 1.2


# --- geometry checks at load --------------------------------------------------------------
def _rows(xy, w=1.1) -> str:
    return HEAD + "".join(f"{float(x)!r}, {float(y)!r}, {w}, {w}\n" for x, y in xy)


def _load_error(folder: Path, message: str) -> None:
    with pytest.raises(TrackFormatError, match=re.escape(message)):
        load_track_dir(folder)


def test_centerline_outside_the_drivable_area_is_refused(tmp_path):
    folder = write_circle_track(tmp_path / "Ring")
    write(folder / "Ring_centerline.csv", _rows(circle_points(radius=3.0)))  # inside the ring's island
    _load_error(folder, "Ring_centerline.csv: the centerline leaves the drivable area: ")


def test_self_intersecting_centerline_is_refused(tmp_path):
    folder = write_circle_track(tmp_path / "Ring")
    a = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    eight = np.stack([5.0 * np.sin(a), 5.0 * np.sin(a) * np.cos(a)], axis=1)  # a figure eight
    write(folder / "Ring_centerline.csv", _rows(eight))
    _load_error(folder, "Ring_centerline.csv: the centerline crosses itself (Self-intersection")


def test_image_outside_the_track_folder_is_refused(tmp_path):
    folder = write_circle_track(tmp_path / "Ring")
    (folder / "Ring_map.png").rename(tmp_path / "elsewhere.png")
    text = (folder / "Ring_map.yaml").read_text().replace("image: Ring_map.png", "image: ../elsewhere.png")
    write(folder / "Ring_map.yaml", text)
    _load_error(folder, "Ring_map.yaml: field 'image' points outside the track folder")


@pytest.mark.parametrize("image, message", [
    (np.zeros((160, 160), np.uint8), "map image has no free pixel (all walls)"),
    (np.full((2, 2), 255, np.uint8), "map image is 2x2 pixels; a track needs at least 16x16"),
])
def test_black_or_tiny_map_is_refused(tmp_path, image, message):
    folder = write_circle_track(tmp_path / "Ring")
    Image.fromarray(image).save(folder / "Ring_map.png")
    _load_error(folder, f"Ring_map.yaml: {message}")


def test_shifted_coordinates_are_refused(tmp_path):
    folder = write_circle_track(tmp_path / "Ring")
    write(folder / "Ring_centerline.csv", _rows(circle_points() + 1e12))
    _load_error(folder, "Ring_centerline.csv: the centerline lies wholly off the map image")
    text = (folder / "Ring_map.yaml").read_text().replace("origin: [-8.0, -8.0", "origin: [999999999992.0, 999999999992.0")
    write(folder / "Ring_map.yaml", text)
    _load_error(folder, "Ring_map.yaml: field 'origin' is (1e+12, 1e+12); coordinates beyond ±100000 m")


def test_one_outlier_point_is_named(tmp_path):
    folder = write_circle_track(tmp_path / "Ring")
    xy = circle_points()
    xy[7] = (1e30, 0.0)
    write(folder / "Ring_centerline.csv", _rows(xy))
    _load_error(folder, "Ring_centerline.csv: data row 8 (1e+30, 0) is an outlier: beyond ±100000 m")
