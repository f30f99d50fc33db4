"""The CLI contract, across every subcommand: a bad flag or input is exit 2 with exactly one line
on stderr that names the file or field, no traceback, nothing written to --out, and no JIT
compile (the error is found before any work). In-process (`ttjax.cli.main`), so the cases cost
milliseconds; three subprocess cases check what only a real process shows (--version, stderr
free of third-party lines). Also: `--help` shows defaults the same way, and the README's command
table lists exactly the subcommands `ttjax --help` does."""

import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import pytest

from ttjax.cli import build_parser, main

REPO = Path(__file__).resolve().parent.parent
RUN_24700 = REPO / "experiments" / "results" / "h200_bgs_warm_24700"
RALLY_CFG = REPO / "experiments" / "rally_quickstart.yaml"
ISR2_CFG = REPO / "experiments" / "isr2_cpu.yaml"
SWEEP_CFG = REPO / "experiments" / "sweep_bgs_vs_ars_small.yaml"

# Lowering to MLIR is counted, not only the backend compile: with the persistent compile cache warm
# a compile is a cache hit, and only the lowering before it shows that jit work started.
_COMPILES = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, *_a, **_k: _COMPILES.append(event) if event in (
        "/jax/core/compile/jaxpr_to_mlir_module_duration", "/jax/core/compile/backend_compile_duration") else None)

HEADER = "traj_id,t,x,y,z\n"


def _rows(traj=0, n=20, t0=0.0):
    out = []
    for i in range(n):
        t = i / 125.0
        out.append(f"{traj},{t0 + t:.6f},0.01000,{1.0 - 5.0 * t:.5f},{0.3 + t - 4.9 * t * t:.5f}\n")
    return out


@pytest.fixture
def f(tmp_path):
    """Bad input files of every kind, and --out targets that must stay untouched."""
    class F:
        pass
    x = F()
    x.tmp = tmp_path
    x.binary = tmp_path / "blob.bin"
    x.binary.write_bytes(bytes(range(256)) * 4)
    x.latin1_yaml = tmp_path / "latin1.yaml"
    x.latin1_yaml.write_bytes(b"player: caf\xe9\nupdates: 2\n")
    x.latin1_json = tmp_path / "latin1.json"
    x.latin1_json.write_bytes(b'{"format": "caf\xe9"}\n')
    x.bad_json = tmp_path / "broken.json"
    x.bad_json.write_text('{"format": "ttjax.ball_model/1",\n  "model": {\n')
    x.bad_yaml = tmp_path / "broken.yaml"
    x.bad_yaml.write_text("task: rally\nlearner: [1, 2\n")
    x.unknown_key_yaml = tmp_path / "unknown.yaml"
    x.unknown_key_yaml.write_text(RALLY_CFG.read_text() + "\nno_such_key: 3\n")
    x.bad_csv = tmp_path / "detections.csv"
    x.bad_csv.write_text(HEADER + "".join(_rows()).replace(",0.01000,", ",abc,", 1))
    x.binary_csv = tmp_path / "binary.csv"
    x.binary_csv.write_bytes(b"traj_id,t,x,y,z\n0,0.0,\x00\x01,2,3\n")
    x.latin1_csv = tmp_path / "latin1.csv"
    x.latin1_csv.write_bytes(HEADER.encode() + b"0,0.0,0.\xe9,1,1\n")
    x.repeated_t = tmp_path / "repeated_t.csv"
    rows = _rows()
    x.repeated_t.write_text(HEADER + "".join(rows[:5] + [rows[4]] + rows[5:]))
    x.scrambled_t = tmp_path / "scrambled_t.csv"
    x.scrambled_t.write_text(HEADER + "".join(rows[::-1]))
    x.run_corrupt = tmp_path / "run_corrupt"
    x.run_corrupt.mkdir()
    (x.run_corrupt / "config.json").write_text('{"task": "rally", "learner": {')
    x.run_binary = tmp_path / "run_binary"
    x.run_binary.mkdir()
    (x.run_binary / "config.json").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    x.run_list = tmp_path / "run_list"
    x.run_list.mkdir()
    (x.run_list / "config.json").write_text("[1, 2, 3]\n")
    x.run_no_ckpt = tmp_path / "run_no_ckpt"        # a good config.json, checkpoints missing or broken
    x.run_no_ckpt.mkdir()
    (x.run_no_ckpt / "config.json").write_text((RUN_24700 / "config.json").read_text())
    x.run_empty_ckpt = tmp_path / "run_empty_ckpt"
    (x.run_empty_ckpt / "checkpoints" / "100").mkdir(parents=True)
    (x.run_empty_ckpt / "config.json").write_text((RUN_24700 / "config.json").read_text())
    x.old_run = tmp_path / "old_run"                  # a finished run's folder: not trained into anew
    (x.old_run / "checkpoints" / "4").mkdir(parents=True)
    (x.old_run / "config.json").write_text("{}\n")
    x.old_sweep = tmp_path / "old_sweep"
    (x.old_sweep / "bgs_sim" / "player1" / "checkpoints").mkdir(parents=True)
    x.not_a_run = tmp_path / "empty_folder"
    x.not_a_run.mkdir()
    x.afile = tmp_path / "afile.txt"
    x.afile.write_text("precious\n")
    x.adir = tmp_path / "adir"
    x.adir.mkdir()
    (x.adir / "keep.txt").write_text("mine\n")
    x.csv_folder = tmp_path / "table.csv"
    x.csv_folder.mkdir()
    x.under_file = x.afile / "sub" / "out"
    x.out = tmp_path / "out"            # a fresh --out that must not appear
    return x


def _s(p):
    return str(p)


# (id, argv from the fixture, what the one line must name). Every case's --out is checked after.
CASES = [
    # --- usage errors (argparse): one line, not a usage block
    ("no-command", lambda f: [], "COMMAND"),
    ("unknown-command", lambda f: ["fly"], "fly"),
    ("ball-missing-p0", lambda f: ["ball", "--v0", "1", "1", "1", "--duration", "1", "--out", _s(f.out) + ".csv"], "--p0"),
    ("ball-bad-float", lambda f: ["ball", "--p0", "a", "0", "0", "--v0", "1", "1", "1", "--duration", "1",
                                  "--out", _s(f.out) + ".csv"], "--p0"),
    ("train-no-config", lambda f: ["train", "--out", _s(f.out)], "config"),
    ("train-unknown-flag", lambda f: ["train", _s(RALLY_CFG), "--out", _s(f.out), "--epochs", "3"], "--epochs"),
    ("pretrain-no-out", lambda f: ["pretrain", _s(RALLY_CFG)], "--out"),
    ("sweep-no-out", lambda f: ["sweep", _s(SWEEP_CFG)], "--out"),
    ("table4-seeds-not-int", lambda f: ["table4", "--out", _s(f.out), "--seeds", "three"], "--seeds"),
    ("table4-bad-racket", lambda f: ["table4", "--out", _s(f.out), "--racket-mode", "wood"], "--racket-mode"),
    ("sysid-bad-frame", lambda f: ["sysid", _s(f.repeated_t), "--out", _s(f.out), "--frame", "robot"], "--frame"),
    ("sysid-bad-timestamps", lambda f: ["sysid", _s(f.repeated_t), "--out", _s(f.out), "--timestamps", "loose"],
     "--timestamps"),
    ("human-model-no-action", lambda f: ["human-model"], "ACTION"),
    ("human-model-estimate-no-player", lambda f: ["human-model", "estimate", _s(f.bad_csv), "--out", _s(f.out)],
     "--player"),
    ("eval-no-run", lambda f: ["eval"], "runs"),
    ("export-no-out", lambda f: ["export", _s(RUN_24700)], "--out"),
    ("isr2-no-out", lambda f: ["isr2", "--player", "player1"], "--out"),
    ("bench-bad-target", lambda f: ["bench", "robot"], "target"),
    ("bench-batch-not-int", lambda f: ["bench", "env", "--batch", "many"], "--batch"),
    ("quickstart-unknown-flag", lambda f: ["quickstart", "--out", _s(f.out), "--fast"], "--fast"),
    ("cell-no-action", lambda f: ["cell"], "ACTION"),
    ("cell-record-no-out", lambda f: ["cell", "record"], "--out"),
    # --- flags with impossible values, found before any work
    ("ball-negative-duration", lambda f: ["ball", "--p0", "0", "1", "0.3", "--v0", "0", "-5", "1", "--duration", "-1",
                                          "--out", _s(f.out) + ".csv"], "--duration"),
    ("ball-out-not-csv", lambda f: ["ball", "--p0", "0", "1", "0.3", "--v0", "0", "-5", "1", "--duration", "1",
                                    "--out", _s(f.out) + ".txt"], "--out"),
    ("table4-zero-seeds", lambda f: ["table4", "--out", _s(f.out), "--seeds", "0"], "--seeds"),
    ("table4-unknown-row", lambda f: ["table4", "--out", _s(f.out), "--rows", "PPO"], "--rows"),
    ("sysid-one-fold", lambda f: ["sysid", _s(f.repeated_t), "--out", _s(f.out), "--folds", "1"], "--folds"),
    ("sysid-bad-transform", lambda f: ["sysid", _s(f.repeated_t), "--out", _s(f.out), "--transform", "1,2"],
     "--transform"),
    ("eval-zero-rallies", lambda f: ["eval", _s(RUN_24700), "--rallies", "0"], "--rallies"),
    ("bench-zero-batch", lambda f: ["bench", "env", "--batch", "0"], "--batch"),
    ("bench-zero-substeps", lambda f: ["bench", "env", "--substeps", "0"], "substeps"),
    ("bench-bad-policy", lambda f: ["bench", "env", "--policy", _s(f.adir)], "--policy"),
    ("bench-bad-servo-model", lambda f: ["bench", "env", "--servo-model", _s(f.adir / "keep.txt")], "keep.txt"),
    ("table4-bad-set", lambda f: ["table4", "--out", _s(f.out), "--set", "algo.no_such=1"], "no_such"),
    ("sweep-config-unknown-key", lambda f: ["sweep", _s(f.unknown_key_yaml), "--out", _s(f.out)], "no_such_key"),
    ("isr2-unknown-player", lambda f: ["isr2", "--player", "nobody", "--out", _s(f.out)], "nobody"),
    ("isr2-bad-set", lambda f: ["isr2", "--player", "player1", "--set", "iterations", "--out", _s(f.out)], "iterations"),
    ("train-bad-set", lambda f: ["train", _s(RALLY_CFG), "--set", "updates=-3", "--out", _s(f.out)], "updates"),
    ("quickstart-bad-set", lambda f: ["quickstart", "--set", "nosuchfield=1", "--out", _s(f.out)], "nosuchfield"),
    # --- binary and non-UTF-8 input files
    ("ball-model-binary", lambda f: ["ball", "--p0", "0", "1", "0.3", "--v0", "0", "-5", "1", "--duration", "1",
                                     "--model", _s(f.binary), "--out", _s(f.out) + ".csv"], "blob.bin"),
    ("ball-model-latin1", lambda f: ["ball", "--p0", "0", "1", "0.3", "--v0", "0", "-5", "1", "--duration", "1",
                                     "--model", _s(f.latin1_json), "--out", _s(f.out) + ".csv"], "latin1.json"),
    ("ball-model-broken-json", lambda f: ["ball", "--p0", "0", "1", "0.3", "--v0", "0", "-5", "1", "--duration", "1",
                                          "--model", _s(f.bad_json), "--out", _s(f.out) + ".csv"], "broken.json:3"),
    ("ball-model-is-folder", lambda f: ["ball", "--p0", "0", "1", "0.3", "--v0", "0", "-5", "1", "--duration", "1",
                                        "--model", _s(f.adir), "--out", _s(f.out) + ".csv"], "adir"),
    ("train-config-binary", lambda f: ["train", _s(f.binary), "--out", _s(f.out)], "blob.bin"),
    ("train-config-latin1", lambda f: ["train", _s(f.latin1_yaml), "--out", _s(f.out)], "latin1.yaml:1"),
    ("train-config-broken-yaml", lambda f: ["train", _s(f.bad_yaml), "--out", _s(f.out)], "broken.yaml"),
    ("train-config-missing", lambda f: ["train", _s(f.tmp / "nope.yaml"), "--out", _s(f.out)], "nope.yaml"),
    ("train-config-unknown-key", lambda f: ["train", _s(f.unknown_key_yaml), "--out", _s(f.out)], "no_such_key"),
    ("pretrain-config-binary", lambda f: ["pretrain", _s(f.binary), "--out", _s(f.out)], "blob.bin"),
    ("sweep-config-latin1", lambda f: ["sweep", _s(f.latin1_yaml), "--out", _s(f.out)], "latin1.yaml"),
    ("quickstart-policy-not-a-run", lambda f: ["quickstart", "--policy", _s(f.not_a_run), "--out", _s(f.out)],
     "--policy"),
    ("quickstart-too-few-throws", lambda f: ["quickstart", "--throws", "4", "--out", _s(f.out)], "--throws"),
    ("quickstart-out-holds-other-files", lambda f: ["quickstart", "--out", _s(f.adir)], "adir"),
    ("quickstart-config-binary", lambda f: ["quickstart", "--config", _s(f.binary), "--out", _s(f.out)], "blob.bin"),
    ("isr2-config-binary", lambda f: ["isr2", "--config", _s(f.binary), "--out", _s(f.out)], "blob.bin"),
    ("sysid-data-binary", lambda f: ["sysid", _s(f.binary_csv), "--out", _s(f.out)], "binary.csv"),
    ("sysid-data-latin1", lambda f: ["sysid", _s(f.latin1_csv), "--out", _s(f.out)], "latin1.csv:2"),
    ("sysid-data-not-a-number", lambda f: ["sysid", _s(f.bad_csv), "--out", _s(f.out)], "detections.csv:2"),
    ("sysid-strict-repeated-time", lambda f: ["sysid", _s(f.repeated_t), "--timestamps", "strict", "--out", _s(f.out)],
     "repeated_t.csv:7"),
    ("sysid-scrambled-time", lambda f: ["sysid", _s(f.scrambled_t), "--out", _s(f.out)], "scrambled_t.csv"),
    ("human-model-estimate-binary", lambda f: ["human-model", "estimate", _s(f.binary_csv), "--player", "me",
                                               "--out", _s(f.out) + ".yaml"], "binary.csv"),
    ("human-model-estimate-json-latin1", lambda f: ["human-model", "estimate", _s(f.latin1_json), "--player", "me",
                                                    "--out", _s(f.out) + ".yaml"], "latin1.json"),
    ("human-model-compare-states-binary", lambda f: ["human-model", "compare", "--states", _s(f.binary.with_suffix(".json")),
                                                     "--out", _s(f.out)], "blob.json"),
    ("human-model-ball-model-broken", lambda f: ["human-model", "compare", "--ball-model", _s(f.bad_json),
                                                 "--out", _s(f.out)], "broken.json"),
    ("eval-config-corrupt", lambda f: ["eval", _s(f.run_corrupt)], "run_corrupt/config.json:1"),
    ("eval-config-binary", lambda f: ["eval", _s(f.run_binary)], "run_binary/config.json"),
    ("eval-config-not-object", lambda f: ["eval", _s(f.run_list)], "run_list/config.json"),
    ("eval-not-a-run", lambda f: ["eval", _s(f.not_a_run)], "empty_folder"),
    ("eval-player-file-binary", lambda f: ["eval", _s(RUN_24700), "--player", "file:" + _s(f.binary)], "blob.bin"),
    ("eval-unknown-player", lambda f: ["eval", _s(RUN_24700), "--player", "nobody"], "nobody"),
    ("export-config-corrupt", lambda f: ["export", _s(f.run_corrupt), "--out", _s(f.out)], "run_corrupt/config.json:1"),
    ("export-config-binary", lambda f: ["export", _s(f.run_binary), "--out", _s(f.out)], "run_binary/config.json"),
    ("export-no-checkpoints", lambda f: ["export", _s(f.run_no_ckpt), "--out", _s(f.out)], "run_no_ckpt"),
    ("export-empty-checkpoint", lambda f: ["export", _s(f.run_empty_ckpt), "--out", _s(f.out)], "run_empty_ckpt"),
    ("eval-empty-checkpoint", lambda f: ["eval", _s(f.run_empty_ckpt)], "run_empty_ckpt"),
    ("train-init-from-empty-checkpoint", lambda f: ["train", _s(RALLY_CFG), "--set", f"init_from={f.run_empty_ckpt}",
                                                    "--out", _s(f.out)], "run_empty_ckpt"),
    ("train-resume-no-checkpoints", lambda f: ["train", _s(RALLY_CFG), "--resume", _s(f.not_a_run), "--out",
                                               _s(f.out)], "empty_folder"),
    ("export-not-a-run", lambda f: ["export", _s(f.not_a_run), "--out", _s(f.out)], "empty_folder"),
    ("cell-record-cell-binary", lambda f: ["cell", "record", "--cell", _s(f.binary), "--out", _s(f.out)], "blob.bin"),
    ("cell-record-cell-broken-yaml", lambda f: ["cell", "record", "--cell", _s(f.bad_yaml), "--out", _s(f.out)],
     "broken.yaml"),
    ("cell-record-zero-episodes", lambda f: ["cell", "record", "--episodes", "0", "--out", _s(f.out)], "--episodes"),
    ("cell-record-run-not-a-run", lambda f: ["cell", "record", "--run", _s(f.not_a_run), "--out", _s(f.out)], "--run"),
    ("eval-cell-file-binary", lambda f: ["eval", _s(RUN_24700), "--cell", _s(f.binary)], "blob.bin"),
    ("sysid-robot-no-data", lambda f: ["sysid-robot", "--out", _s(f.out)], "data"),
    ("sysid-robot-one-fold", lambda f: ["sysid-robot", _s(f.bad_csv), "--folds", "1", "--out", _s(f.out)], "--folds"),
    ("sysid-robot-window-too-long", lambda f: ["sysid-robot", _s(f.bad_csv), "--window-s", "9", "--out", _s(f.out)],
     "--window-s"),
    ("sysid-robot-data-binary", lambda f: ["sysid-robot", _s(f.binary_csv), "--out", _s(f.out)], "binary.csv"),
    ("sysid-robot-data-latin1", lambda f: ["sysid-robot", _s(f.latin1_csv), "--out", _s(f.out)], "latin1.csv"),
    ("sysid-robot-data-missing", lambda f: ["sysid-robot", _s(f.tmp / "nope.csv"), "--out", _s(f.out)], "nope.csv"),
    ("sysid-robot-data-not-a-joint-log", lambda f: ["sysid-robot", _s(f.bad_csv), "--out", _s(f.out)], "detections.csv"),
    # --- --out naming an existing file, a path under a file, or (for file outputs) a folder
    ("train-out-is-file", lambda f: ["train", _s(RALLY_CFG), "--out", _s(f.afile)], "afile.txt"),
    ("train-out-under-file", lambda f: ["train", _s(RALLY_CFG), "--out", _s(f.under_file)], "afile.txt"),
    ("pretrain-out-is-file", lambda f: ["pretrain", _s(RALLY_CFG), "--out", _s(f.afile)], "afile.txt"),
    ("sweep-out-is-file", lambda f: ["sweep", _s(SWEEP_CFG), "--out", _s(f.afile)], "afile.txt"),
    ("table4-out-is-file", lambda f: ["table4", "--out", _s(f.afile)], "afile.txt"),
    ("sysid-out-is-file", lambda f: ["sysid", _s(f.repeated_t), "--out", _s(f.afile)], "afile.txt"),
    ("sysid-out-holds-other-files", lambda f: ["sysid", _s(f.repeated_t), "--out", _s(f.adir)], "adir"),
    ("isr2-out-is-file", lambda f: ["isr2", "--player", "player1", "--out", _s(f.afile)], "afile.txt"),
    ("eval-out-is-file", lambda f: ["eval", _s(RUN_24700), "--out", _s(f.afile)], "afile.txt"),
    ("export-out-is-file", lambda f: ["export", _s(RUN_24700), "--out", _s(f.afile)], "afile.txt"),
    ("quickstart-out-is-file", lambda f: ["quickstart", "--out", _s(f.afile)], "afile.txt"),
    ("export-out-is-the-run", lambda f: ["export", _s(f.old_run), "--out", _s(f.old_run)], "old_run"),
    ("export-out-holds-other-files", lambda f: ["export", _s(RUN_24700), "--out", _s(f.adir)], "adir"),
    ("train-out-holds-a-run", lambda f: ["train", _s(RALLY_CFG), "--out", _s(f.old_run)], "--resume"),
    ("pretrain-out-holds-a-run", lambda f: ["pretrain", _s(RALLY_CFG), "--out", _s(f.old_run)], "old_run"),
    ("sweep-out-holds-a-sweep", lambda f: ["sweep", _s(SWEEP_CFG), "--out", _s(f.old_sweep)], "old_sweep"),
    ("ball-out-is-folder", lambda f: ["ball", "--p0", "0", "1", "0.3", "--v0", "0", "-5", "1", "--duration", "1",
                                      "--out", _s(f.csv_folder)], "table.csv"),
    ("ball-out-under-file", lambda f: ["ball", "--p0", "0", "1", "0.3", "--v0", "0", "-5", "1", "--duration", "1",
                                       "--out", _s(f.afile) + "/x.csv"], "afile.txt"),
    ("human-model-estimate-out-is-folder", lambda f: ["human-model", "estimate", _s(f.repeated_t), "--player", "me",
                                                      "--out", _s(f.adir)], "adir"),
    ("sysid-racket-ball-missing", lambda f: ["sysid-racket", _s(f.tmp / "nope.csv"), _s(f.bad_csv), "--out", _s(f.out)],
     "nope.csv"),
    ("sysid-racket-joints-not-a-joint-log", lambda f: ["sysid-racket", _s(f.repeated_t), _s(f.bad_csv), "--out",
                                                       _s(f.out)], "detections.csv"),
    ("sysid-racket-one-fold", lambda f: ["sysid-racket", _s(f.repeated_t), _s(f.bad_csv), "--folds", "1", "--out",
                                         _s(f.out)], "--folds"),
    ("sysid-racket-out-is-file", lambda f: ["sysid-racket", _s(f.repeated_t), _s(f.bad_csv), "--out", _s(f.afile)],
     "afile.txt"),
    ("sysid-robot-out-is-file", lambda f: ["sysid-robot", _s(f.bad_csv), "--out", _s(f.afile)], "afile.txt"),
    ("cell-record-out-is-file", lambda f: ["cell", "record", "--out", _s(f.afile)], "afile.txt"),
    ("human-model-compare-out-is-file", lambda f: ["human-model", "compare", "--out", _s(f.afile)], "afile.txt"),
]


def _call(argv, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("argv_of, needle", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_nothing_written(f, capsys, argv_of, needle):
    if "blob.json" in needle:
        f.binary.rename(f.binary.with_suffix(".json"))
    before = sorted(p.name for p in f.tmp.iterdir())
    argv = argv_of(f)
    if argv and not argv[0].startswith("-") and argv[0] != "fly" and argv[0] not in _subcommand_names():
        pytest.skip(f"no `ttjax {argv[0]}` in this checkout yet")
    n_compiles = len(_COMPILES)
    rc, _out, err = _call(argv, capsys)
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err and needle in lines[0], err
    assert re.match(r"^ttjax( [\w-]+)*: error: ", lines[0]), lines[0]
    assert len(_COMPILES) == n_compiles, f"the error came after {len(_COMPILES) - n_compiles} JIT compile(s)"
    # Nothing written: no new entry beside the inputs (no --out, no temp folder), inputs untouched.
    assert sorted(p.name for p in f.tmp.iterdir()) == before
    assert f.afile.read_text() == "precious\n" and sorted(p.name for p in f.adir.iterdir()) == ["keep.txt"]
    assert sorted(p.name for p in f.old_run.iterdir()) == ["checkpoints", "config.json"]
    assert [p.name for p in (f.old_run / "checkpoints").iterdir()] == ["4"]


def test_enough_cases_across_all_subcommands():
    commands = {argv[0] for argv in (c[1](_Paths()) for c in CASES) if argv}
    assert len(CASES) >= 50
    assert set(_subcommand_names()) <= commands, set(_subcommand_names()) - commands


class _Paths:
    """Stand-in paths so the case table can be read without files."""

    def __getattr__(self, name):
        return Path("/nonexistent") / name


def _subcommand_names():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return list(sub.choices)


def test_help_shows_defaults_the_same_way(capsys):
    """Each option with a default other than None/off says `(default: X)` once in its help."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    parsers = dict(sub.choices)
    for name, p in list(parsers.items()):       # nested actions (human-model estimate / compare)
        for a in p._actions:
            if a.choices and isinstance(a.choices, dict):
                parsers.update({f"{name} {k}": v for k, v in a.choices.items()})
    for name, p in parsers.items():
        assert "(default " not in p.format_help(), name
        for action in p._actions:
            if action.option_strings and action.help and action.default is not None and action.default is not False \
                    and action.default not in ([], "==SUPPRESS=="):
                text = " ".join(p._get_formatter()._format_action(action).split())
                assert text.count("(default: ") == 1, (name, action.option_strings, text)


def _readme_commands():
    text = (REPO / "README.md").read_text()
    return re.findall(r"^\| `ttjax ([\w-]+)[^`]*` \|", text, re.M)


def test_readme_command_table_equals_help():
    assert sorted(_readme_commands()) == sorted(_subcommand_names())


def _cli(*argv):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    env.setdefault("JAX_PLATFORMS", "cpu")
    return subprocess.run([sys.executable, "-m", "ttjax.cli", *argv], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=120)


def test_version_subprocess():
    from ttjax import __version__

    r = _cli("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"ttjax {__version__}" and r.stderr == ""


def test_stderr_has_no_third_party_lines_subprocess(tmp_path):
    """A command that imports mujoco.mjx and fails on its input: the one error line is all there is
    (mujoco-mjx prints "Failed to import warp" where the optional warp backend is absent)."""
    (tmp_path / "run" ).mkdir()
    (tmp_path / "run" / "config.json").write_text("{")
    r = _cli("export", str(tmp_path / "run"), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and r.stdout == "", (r.stdout, r.stderr)
    assert len(r.stderr.splitlines()) == 1 and "config.json" in r.stderr, r.stderr


def test_usage_error_subprocess():
    r = _cli("sysid", "--frame", "robot")
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1 and r.stderr.startswith("ttjax sysid: error: ")


def test_outputs_have_normal_modes(tmp_path):
    """Atomic writes go through mkstemp (0600) and mkdtemp (0700); what lands has the modes a plain
    open/mkdir gives (0644/0755 under umask 022), and a replaced folder holds only the new files."""
    from ttjax.runs import atomic_write_text, replace_dir

    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.json", "{}\n")
        out = tmp_path / "report"
        out.mkdir()
        (out / "stale.png").write_text("old")
        new = Path(__import__("tempfile").mkdtemp(dir=tmp_path))
        (new / "report.json").write_text("{}")
        replace_dir(new, out)
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o644
    assert out.stat().st_mode & 0o777 == 0o755
    assert sorted(p.name for p in out.iterdir()) == ["report.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "report"]
