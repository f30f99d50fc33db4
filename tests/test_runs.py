"""ttjax.runs.RunDir: metrics.csv grows by appended rows and is rewritten only for a new column."""

import csv
import io
import re
import time

from ttjax.runs import Progress, RunDir


def _read(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_metrics_append_new_column_resume_truncate(tmp_path):
    run = RunDir(tmp_path, tensorboard=False)
    for u in range(1, 4):
        run.log({"update": u, "loss": 0.5 / u})
    size = (tmp_path / "metrics.csv").stat().st_size
    run.log({"update": 4, "loss": 0.1, "eval_hit_rate": 0.25})     # a new column: header rewritten
    run.log({"update": 5, "loss": 0.05})
    rows = _read(tmp_path / "metrics.csv")
    assert [r["update"] for r in rows] == ["1", "2", "3", "4", "5"]
    assert rows[3]["eval_hit_rate"] == "0.25" and rows[4]["eval_hit_rate"] == "" and rows[0]["eval_hit_rate"] == ""
    assert (tmp_path / "metrics.csv").stat().st_size > size

    again = RunDir(tmp_path, resume=True, tensorboard=False)     # a resumed run appends after the rows
    again.truncate("update", 4)
    again.log({"update": 5, "loss": 0.07})
    again.log({"update": 6, "loss": 0.06, "eval_hit_rate": 0.5})
    rows = _read(tmp_path / "metrics.csv")
    assert [(r["update"], r["loss"], r["eval_hit_rate"]) for r in rows[3:]] == [
        ("4", "0.1", "0.25"), ("5", "0.07", ""), ("6", "0.06", "0.5")]
    assert len(rows) == 6 and [r["update"] for r in again.rows] == [1, 2, 3, 4, 5, 6]


def test_progress_rate_counts_only_this_process_units():
    """A resumed run (start=50) reports the rate of the units it did itself, not all since update 0."""
    buf = io.StringIO()
    t0 = time.perf_counter()
    bar = Progress(100, stream=buf, start=50)
    time.sleep(0.2)
    bar.update(60, force=True)
    elapsed = time.perf_counter() - t0
    rate = float(re.search(r"\] +([0-9.]+) updates/s", buf.getvalue()).group(1))
    assert 9.0 < rate * elapsed < 15.0, (rate, elapsed, buf.getvalue())    # 10 units, not 60


def test_resume_reads_a_gzipped_metrics_csv_and_writes_it_whole(tmp_path):
    import gzip

    run = RunDir(tmp_path, tensorboard=False)
    for u in (1, 2, 3):
        run.log({"update": u, "return_mean": 0.5 * u})
    with open(tmp_path / "metrics.csv", "rb") as fh, gzip.open(tmp_path / "metrics.csv.gz", "wb") as gz:
        gz.write(fh.read())
    (tmp_path / "metrics.csv").unlink()             # a committed run keeps only the .gz
    again = RunDir(tmp_path, resume=True, tensorboard=False)
    assert [r["update"] for r in again.rows] == [1, 2, 3]
    again.log({"update": 4, "return_mean": 2.0})
    with open(tmp_path / "metrics.csv") as fh:
        assert [int(r["update"]) for r in csv.DictReader(fh)] == [1, 2, 3, 4]
