"""Bad detection files are refused with one InputError naming file, line and problem; nothing written."""

import re
from pathlib import Path

import numpy as np
import pytest

from ttjax.cli import main
from ttjax.errors import InputError
from ttjax.sysid import io

HEADER = "traj_id,t,x,y,z\n"


def _good_rows(traj=0, n=20, t0=0.0, scale=1.0):
    t = t0 + np.arange(n) / 125.0
    y = 1.0 - 5.0 * (t - t0)
    z = 0.3 + 1.0 * (t - t0) - 4.9 * (t - t0) ** 2
    return "".join(f"{traj},{ti:.6f},{0.01 * scale:.5f},{yi * scale:.5f},{zi * scale:.5f}\n"
                   for ti, yi, zi in zip(t, y, z))


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "d.csv"
    p.write_text(text)
    return p


def test_good_file_loads(tmp_path):
    tr = io.load_csv(_write(tmp_path, HEADER + _good_rows(0) + _good_rows(1, n=15, t0=3.0)))
    assert tr.n_trajectories == 2 and tr.n_points == 35
    assert tr.t_s[1, 0] == 0.0 and tr.valid[1].sum() == 15 and not tr.valid[1, 15:].any()
    assert tr.line[1, 0] == 22


def test_a_stream_of_throws_under_one_id_is_cut_at_its_gaps(tmp_path):
    """One id for a whole session (a rig that does not number its throws): no detection for more
    than io.FLIGHT_GAP_S means the ball left the view, so each part is a flight of its own; a part
    too short to fit is dropped and counted."""
    rows = _good_rows(0) + _good_rows(0, n=15, t0=2.0) + _good_rows(0, n=5, t0=4.0) + _good_rows(0, n=20, t0=5.0)
    tr = io.load_csv(_write(tmp_path, HEADER + rows + _good_rows(1, t0=0.5)))
    cut, info = io.split_at_gaps(tr)
    assert info == {"gaps": 3, "trajectories_cut": 1, "pieces": 4, "pieces_dropped": 1, "points_dropped": 5}
    assert cut.traj_id == ("0/g0", "0/g1", "0/g3", "1")
    assert [int(v) for v in cut.valid.sum(1)] == [20, 15, 20, 20] and np.all(cut.t_s[:, 0] == 0.0)
    np.testing.assert_allclose(cut.t0_s, [0.0, 2.0, 5.0, 0.5])
    assert cut.line[2, 0] == 2 + 20 + 15 + 5          # CSV lines still name the rows
    same, none = io.split_at_gaps(cut)
    assert none["gaps"] == 0 and same is cut


@pytest.mark.parametrize("mutate, line, words", [
    (lambda rows: rows.replace("traj_id,t,x,y,z", "traj_id,t,x,y"), 1, "missing column"),
    (lambda rows: rows.replace(",0.01000,", ",abc,", 1), 2, "not a number"),
    (lambda rows: rows.replace(",0.01000,", ",nan,", 1), 2, "NaN"),
    (lambda rows: rows.replace("0,0.040000,", "0,0.010000,", 1), 7, "time not increasing"),
])
def test_bad_files_name_line_and_problem(tmp_path, mutate, line, words):
    text = mutate(HEADER + _good_rows(0))
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as err:
        io.load_csv(path)
    msg = str(err.value)
    assert f"{path}:{line}" in msg and words in msg and "\n" not in msg


def test_too_few_points(tmp_path):
    path = _write(tmp_path, HEADER + _good_rows(0) + _good_rows(7, n=5, t0=2.0))
    with pytest.raises(InputError, match=r"d.csv:22.*trajectory 7 has 5 points"):
        io.load_csv(path)


def test_millimetres_refused(tmp_path):
    path = _write(tmp_path, HEADER + _good_rows(0, scale=1000.0))
    with pytest.raises(InputError, match="millimetres"):
        io.load_csv(path)


@pytest.mark.parametrize("factor, unit", [(1e3, "milliseconds"), (1e6, "microseconds"), (1e9, "nanoseconds")])
def test_time_in_another_unit_refused_with_the_factor(tmp_path, factor, unit):
    rows = "".join(f"0,{i / 125.0 * factor:.1f},0.0,{1.0 - 0.04 * i:.5f},0.3\n" for i in range(20))
    with pytest.raises(InputError, match=rf"d.csv:3: field 't'.*looks like {unit}.*divide t by {re.escape(f'{factor:g}')}"):
        io.load_csv(_write(tmp_path, HEADER + rows))


def test_cli_bad_file_exit_2_and_nothing_written(tmp_path, capsys):
    path = _write(tmp_path, HEADER + _good_rows(0).replace(",0.01000,", ",x1,", 1))
    out = tmp_path / "out"
    assert main(["sysid", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not a number" in err and f"{path}:2" in err
    assert not out.exists() and not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_cli_bad_fit_step_named(tmp_path, capsys):
    path = _write(tmp_path, HEADER + _good_rows(0))
    assert main(["sysid", str(path), "--out", str(tmp_path / "out"), "--fit-step-ms", "0"]) == 2
    err = capsys.readouterr().err
    assert "--fit-step-ms" in err and "between 1 and 40 ms" in err
    assert not (tmp_path / "out").exists()


def test_repair_sorts_late_frames_drops_duplicates_and_counts_them(tmp_path):
    """Camera logs repeat a frame, write one late, or stamp two detections with one time: repair
    (the CLI's default) sorts the late frame in, drops the exact duplicate, and drops (or averages)
    the rows of one time with different positions; each is counted. Strict refuses the file."""
    rows = _good_rows(0, n=30).splitlines(keepends=True)
    late = rows[:10] + [rows[11], rows[10]] + rows[12:]            # one frame out of order
    dup = late[:15] + [late[14]] + late[15:]                          # an exact duplicate
    t_same = dup[20].split(",")[1]
    clash = dup[:21] + [f"0,{t_same},0.05000,0.5,0.4\n"] + dup[21:]  # same t, another position
    path = _write(tmp_path, HEADER + "".join(clash) + _good_rows(1, t0=1.0))
    with pytest.raises(InputError, match="time not increasing"):
        io.load_csv(path)
    tr, info = io.read_detections(path)
    assert info["frames_reordered"] == 1 and info["exact_duplicates_dropped"] == 1
    assert info["same_time_groups"] == 1 and info["same_time_rows_dropped"] == 2
    assert info["trajectories_repaired"] == 1
    assert tr.valid[0].sum() == 30 - 1 and np.all(np.diff(tr.t_s[0][tr.valid[0]]) > 0)
    avg, info = io.read_detections(path, same_time="average")
    assert info["same_time_rows_averaged"] == 2 and avg.valid[0].sum() == 30
    k = int(np.argmin(np.abs(avg.t_s[0] - (float(t_same) - avg.t0_s[0]))))
    assert avg.pos_m[0, k, 0] == pytest.approx((0.01 + 0.05) / 2)


def test_repair_refuses_many_frames_out_of_order(tmp_path):
    rows = _good_rows(0, n=30).splitlines(keepends=True)
    path = _write(tmp_path, HEADER + "".join(rows[15:] + rows[:15]))
    with pytest.raises(InputError, match=r"d.csv:\d+: field 't': 15 of 30 rows .* out of time order"):
        io.read_detections(path)
