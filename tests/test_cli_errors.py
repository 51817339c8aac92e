"""Errors that used to come late or unnamed: a value of the wrong type is refused before any work,
naming its key; every command ends an error with one line (no traceback unless --verbose); a
failed run leaves no empty run folder, and one that kept a checkpoint is marked FAILED and warns
when it is used; long object names keep their columns. docs/hostile-inputs.md lists these."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf, open_dict

from tests.conftest import ROOT, compose
from tripose.run.config import ConfigError, validate
from tripose.run.errors import FAILED, HINT, RunFolderGuard, UnfinishedRunWarning, clear_failed, take_verbose_flag
from tripose.run.folders import find_checkpoint, run_cli
from tripose.run.overrides import check_overrides, exit_on_bad_overrides


def _train(args: list[str], tmp_path: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    """``python -m tripose.train`` as a user runs it, its cache in ``tmp_path``."""
    cmd = [sys.executable, "-m", "tripose.train", *args, f"paths.cache_dir={tmp_path / 'cache'}"]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _last_line(text: str) -> str:
    return text.strip().splitlines()[-1]


# --- 1a. the type of every command-line value, before Hydra starts -------------------------------
@pytest.mark.parametrize("args, message", [
    (["data.batch_size=10.5"], "data.batch_size must be an integer (default 100), got 10.5"),
    (["data.batch_size=10.0"], "data.batch_size must be an integer (default 100), got 10.0: write 10"),
    (["trainer.max_epochs=1.5"], "trainer.max_epochs must be an integer (default 20), got 1.5"),
    (["trainer.max_epochs=two"], "trainer.max_epochs must be an integer (default 20), got 'two'"),
    (["data.batch_size=[16,32]"], "data.batch_size must be an integer (default 100), got [16, 32]"),
    (["-m", "data.batch_size=10,20.5"], "data.batch_size must be an integer (default 100), got 20.5"),
    (["-m", "seed=range(0.5,2)"], "seed must be an integer (default 0), got 0.5"),
    (["optimizer.lr=fast"], "optimizer.lr must be a number (default 0.001), got 'fast'"),
    (["test_best=1"], "test_best must be true or false (default true), got 1"),
    (["views.inplane=yes"], "views.inplane must be true or false (default true), got 'yes'"),
    (["data=linemod", "data.root=/x", "data.min_visib=high"], "data.min_visib must be a number (default 0.7), got 'high'"),
])
def test_override_of_the_wrong_type_names_its_key_and_default(args, message):
    with pytest.raises(ConfigError) as e:
        check_overrides(args)
    assert str(e.value) == message


@pytest.mark.parametrize("args", [
    ["optimizer.lr=1", "views.distance=1", "loss.margin=4"],  # an integer where a float belongs
    ["render_workers=auto", "+experiment=lmo_colour", "trainer.devices=auto"],  # integer keys that take a word
    ["data.batch_size=null", "trainer.max_epochs=null"],  # null passes: validate decides
    ["-m", "seed=range(0,3)", "data.batch_size=16,32"],
    ["data.batch_size=${data.steps_per_epoch}"],  # an interpolation is resolved later
    ["+new.key=1", "new.key=two"],  # a key of one's own has no default to compare with
    ["patch.channels=[rgb]", "data.crop=box", "retrieval.inplane_tta=[-7.5,7.5]"],  # lists and strings are not type-checked
])
def test_overrides_of_the_right_type_pass(args):
    check_overrides(args)


def test_wrong_type_on_the_command_line_is_one_line():
    with pytest.raises(SystemExit, match=r"^tripose\.train: data\.batch_size must be an integer \(default 100\), got 10\.5$"):
        exit_on_bad_overrides(["data.batch_size=10.5"], "tripose.train")


# --- 1b. validate() on configs made in Python -----------------------------------------------------
@pytest.mark.parametrize("key, value, message", [
    ("data.batch_size", "10", "data.batch_size must be an integer >= 1, got '10'"),
    ("data.batch_size", 10.5, "data.batch_size must be an integer >= 1, got 10.5"),
    ("data.steps_per_epoch", True, "data.steps_per_epoch must be an integer >= 1, got True"),
    ("data.val_per_object", 0, "data.val_per_object must be >= 1, got 0"),
    ("data.test_per_object", "all", "data.test_per_object must be an integer >= 1, got 'all'"),
    ("trainer.max_epochs", 1.5, "trainer.max_epochs must be an integer >= 1 or null, got 1.5"),
    ("trainer.max_epochs", "two", "trainer.max_epochs must be an integer >= 1 or null, got 'two'"),
    ("patch.size", 64.0, "patch.size must be an integer, got 64.0"),
    ("model.descriptor_dim", "32", "model.descriptor_dim must be an integer >= 1, got '32'"),
    ("views.db_level", 2.5, "views.db_level must be an integer, got 2.5"),
    ("views.train_level", "3", "views.train_level must be an integer, got '3'"),
    ("optimizer.lr", -0.001, "optimizer.lr must be >= 0, got -0.001"),
    ("optimizer.lr", "1e-3", "optimizer.lr must be a number, got '1e-3'"),
    ("seed", -1, "seed must be an integer in [0, 4294967295] (numpy's seeds), got -1"),
    ("seed", "0", "seed must be an integer, got '0'"),
    ("patch.cube", "big", "patch.cube must be a number, got 'big'"),
    ("data.p_same_object", "half", "data.p_same_object must be a number, got 'half'"),
    ("retrieval.k", 1.5, "retrieval.k must be an integer >= 1, got 1.5"),
])
def test_validate_checks_the_type_before_comparing(key, value, message):
    cfg = compose([])
    with open_dict(cfg):
        OmegaConf.update(cfg, key, value, merge=False)
    with pytest.raises(ConfigError) as e:
        validate(cfg)
    assert str(e.value) == message


def test_validate_takes_null_epochs_and_a_batch_of_one():
    # One batch row is a whole triplet (anchor, puller, pusher): a batch of 1 trains.
    validate(compose(["trainer.max_epochs=null", "data.batch_size=1"]))


# --- 2. one line, no traceback ----------------------------------------------------------------------
def _run_cli(monkeypatch, capsys, main, *flags: str) -> tuple[int | str, str]:
    monkeypatch.setenv("TRIPOSE_VERBOSE", "0")  # restored after the test, whatever --verbose sets
    monkeypatch.setattr(sys, "argv", ["tripose-evaluate", "run_dir=/nowhere", *flags])
    with pytest.raises(SystemExit) as e:
        run_cli(main, "tripose.evaluate", ("run_dir",))
    return e.value.code, capsys.readouterr().err


def test_run_commands_end_any_error_in_one_line(monkeypatch, capsys):
    def boom():
        raise RuntimeError("index out of range\n  in the matcher")

    code, _ = _run_cli(monkeypatch, capsys, boom)
    assert code == f"tripose.evaluate: RuntimeError: index out of range in the matcher  {HINT}"

    def bad_value():
        raise ConfigError("retrieval.k must be >= 1, got 0")

    code, _ = _run_cli(monkeypatch, capsys, bad_value)
    assert code == "tripose.evaluate: retrieval.k must be >= 1, got 0"

    def ctrl_c():
        raise KeyboardInterrupt

    code, err = _run_cli(monkeypatch, capsys, ctrl_c)
    assert code == 130 and err.strip() == "tripose.evaluate: interrupted"


def test_verbose_keeps_the_traceback_and_leaves_the_arguments(monkeypatch, capsys):
    seen = []

    def boom():
        seen.append(list(sys.argv))
        raise RuntimeError("boom")

    monkeypatch.setenv("TRIPOSE_VERBOSE", "0")
    monkeypatch.setattr(sys, "argv", ["tripose-evaluate", "--verbose", "run_dir=/nowhere"])
    with pytest.raises(RuntimeError, match="boom"):
        run_cli(boom, "tripose.evaluate", ("run_dir",))
    assert seen == [["tripose-evaluate", "run_dir=/nowhere"]] and os.environ["TRIPOSE_VERBOSE"] == "1"
    argv = ["prog", "a=1", "--verbose"]
    assert take_verbose_flag(argv) and argv == ["prog", "a=1"]


def test_config_error_is_one_line_and_the_empty_run_folder_goes(tmp_path):
    run = tmp_path / "run"
    out = _train(["data.batch_size=0", f"hydra.run.dir={run}"], tmp_path)
    assert out.returncode == 1
    assert "Traceback" not in out.stderr and "Error executing job" not in out.stderr
    assert _last_line(out.stderr) == (f"tripose.train: data.batch_size must be >= 1, got 0 "
                                      f"(run folder {run} removed: it held no checkpoint)")
    assert not run.exists()


def test_verbose_shows_the_traceback(tmp_path):
    run = tmp_path / "run"
    out = _train(["--verbose", "data.batch_size=0", f"hydra.run.dir={run}"], tmp_path)
    assert out.returncode == 1
    assert "Traceback" in out.stderr and "ConfigError: data.batch_size must be >= 1, got 0" in out.stderr
    assert f"tripose.train: (run folder {run} removed: it held no checkpoint)" in out.stderr
    assert not run.exists()


def test_corrupt_mesh_is_one_line(tmp_path):
    meshes, run = tmp_path / "meshes", tmp_path / "run"
    meshes.mkdir()
    (meshes / "junk.ply").write_bytes(b"\x00garbage, not a mesh\xff" * 20)
    out = _train(["data=meshes", f"data.root={meshes}", f"hydra.run.dir={run}"], tmp_path)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    line = _last_line(out.stderr)
    assert line.startswith(f"tripose.train: could not read mesh {meshes / 'junk.ply'}: ")
    assert line.endswith(f"(run folder {run} removed: it held no checkpoint)")
    assert not run.exists()


def _unwritable(tmp_path: Path) -> Path:
    """A folder no run folder can be made in: read-only, or for root (whom permissions do not
    stop) sysfs, which refuses new folders to anyone."""
    ro = tmp_path / "read-only"
    ro.mkdir()
    ro.chmod(0o555)
    if not os.access(ro, os.W_OK):
        return ro
    try:
        os.mkdir("/sys/tripose-test")
    except OSError:
        return Path("/sys/tripose-test")
    os.rmdir("/sys/tripose-test")
    pytest.skip("no folder here refuses a new folder to this user")


def test_unwritable_output_folder_is_one_line(tmp_path):
    parent = _unwritable(tmp_path)
    try:
        out = _train([f"hydra.run.dir={parent / 'run'}"], tmp_path)
    finally:
        (tmp_path / "read-only").chmod(0o755)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    line = _last_line(out.stderr)
    assert line.startswith("tripose.train: cannot set up the run folder: [Errno ") and str(parent) in line


@pytest.mark.slow
def test_failed_sweep_jobs_leave_no_job_folder(tmp_path):
    sweep = tmp_path / "sweep"
    out = _train(["-m", "data.batch_size=0,-1", f"hydra.sweep.dir={sweep}"], tmp_path)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    for job, size in ((0, 0), (1, -1)):  # both jobs ran: a failed one does not stop the sweep
        assert (f"tripose.train: data.batch_size must be >= 1, got {size} "
                f"(run folder {sweep / str(job)} removed: it held no checkpoint)") in out.stderr
        assert not (sweep / str(job)).exists()


# --- 3. what a failed run leaves ---------------------------------------------------------------------
def _hydra_folder(path: Path) -> Path:
    """A run folder as Hydra leaves it when the task starts."""
    (path / ".hydra").mkdir(parents=True)
    (path / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (path / "train.log").write_text("")
    return path


def _checkpoint(path: Path, epoch: int = 3, step: int = 40) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"epoch": epoch, "global_step": step, "callbacks": {}}, path)
    return path


def test_a_failed_new_run_without_a_checkpoint_is_removed(tmp_path):
    run = _hydra_folder(tmp_path / "run")
    guard = RunFolderGuard(run)
    assert guard.settle("data.batch_size must be >= 1, got 0") == f" (run folder {run} removed: it held no checkpoint)"
    assert not run.exists()


def test_a_failed_run_with_a_checkpoint_is_kept_marked_and_warns(tmp_path):
    run = _hydra_folder(tmp_path / "run")
    guard = RunFolderGuard(run)
    _checkpoint(run / "checkpoints" / "last.ckpt")  # the run got through epoch 3, then Ctrl-C
    assert guard.settle("interrupted") == f" (run folder {run} kept: it holds a checkpoint; marked {FAILED})"
    assert (run / FAILED).read_text() == "interrupted\n"
    with pytest.warns(UnfinishedRunWarning, match=rf"^run {run} did not finish: interrupted; its checkpoint last\.ckpt "
                                                   r"is from epoch 3 \(step 40\)$"):
        assert find_checkpoint(run) == run / "checkpoints" / "last.ckpt"
    clear_failed(run)  # a resumed run that finished
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", UnfinishedRunWarning)
        find_checkpoint(run)


def test_folders_not_made_by_the_failed_run_stay_as_they_were(tmp_path):
    # hydra.run.dir pointed at a folder with files of its own: never removed.
    other = _hydra_folder(tmp_path / "other")
    (other / "notes.txt").write_text("mine")
    assert RunFolderGuard(other).settle("boom") == "" and (other / "notes.txt").is_file()
    # resume= of a finished run that fails before it trains: its checkpoint is older than the failure.
    done = _hydra_folder(tmp_path / "done")
    ckpt = _checkpoint(done / "checkpoints" / "last.ckpt")
    old = time.time() - 100
    os.utime(ckpt, (old, old))
    assert RunFolderGuard(done, new=False).settle("bad override") == ""
    assert ckpt.is_file() and not (done / FAILED).exists()


@pytest.mark.slow
def test_ctrl_c_after_an_epoch_keeps_the_run_marked_failed_until_resumed(tmp_path):
    run = tmp_path / "run"
    args = ["data.num_objects=2", "data.test_per_object=6", "views.db_level=0", "views.train_level=1",
            "views.inplane=false", "patch.size=32", "data.val_per_object=3", "data.batch_size=16",
            "data.steps_per_epoch=20", "trainer.max_epochs=100", "trainer.enable_progress_bar=false"]
    cmd = [sys.executable, "-m", "tripose.train", *args, f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={run}"]
    # faulthandler: should the shutdown ever hang, SIGABRT below prints every thread's stack.
    # preexec_fn: a suite started in the background of a non-interactive shell (CI, nohup) runs
    # with SIGINT ignored, which its children inherit, and Python then leaves Ctrl-C ignored, as
    # a user who starts a training that way asks: the training here gets the terminal's default.
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONFAULTHANDLER": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 300
        while not (run / "checkpoints" / "last.ckpt").is_file():
            assert proc.poll() is None, proc.stderr.read()[-3000:]
            assert time.monotonic() < deadline, "no checkpoint in 300 s"
            time.sleep(0.1)
        time.sleep(1.0)  # the checkpoint written whole, the next epoch's steps running
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=300)  # on 2 loaded cores the shutdown took up to 50 s
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)
            _, err = proc.communicate(timeout=30)
            pytest.fail(f"no exit 300 s after Ctrl-C; the stacks:\n{err[-6000:]}")
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "Traceback" not in err
    assert _last_line(err) == f"tripose.train: interrupted (run folder {run} kept: it holds a checkpoint; marked {FAILED})"
    assert (run / FAILED).read_text() == "interrupted\n" and not (run / "metrics.json").exists()
    with pytest.warns(UnfinishedRunWarning, match=rf"^run {run} did not finish: interrupted; its checkpoint "):
        last = find_checkpoint(run, "last")
    epoch = torch.load(last, weights_only=True, map_location="cpu")["epoch"]
    # Resumed to its end (one epoch more), the run has finished: no marker, no warning.
    out = _train([f"resume={run}", f"trainer.max_epochs={epoch + 2}"], tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert (run / "metrics.json").is_file() and not (run / FAILED).exists()


# --- 4. --help points to the data groups' own keys ------------------------------------------------------
def test_help_says_how_to_see_a_data_groups_keys(tmp_path):
    out = _train(["--help"], tmp_path)
    assert out.returncode == 0
    assert "tripose-train data=meshes --help" in out.stdout and "tripose-train data=linemod --help" in out.stdout
    assert "--verbose" in out.stdout


# --- 5. long object names ---------------------------------------------------------------------------------
LONG = "a_very_long_object_name_1"  # 25 characters


def test_long_object_names_keep_their_columns_in_the_set_table():
    from tripose.data.sets import summary

    class Counted:  # what summary() reads of a SampleSet
        def __init__(self, counts: list[int]) -> None:
            self._counts, self.real, self.scene = counts, torch.zeros(1, dtype=torch.bool), torch.zeros(1, dtype=torch.bool)

        def __len__(self) -> int:
            return sum(self._counts)

        def counts(self, n: int) -> list[int]:
            return self._counts

    names = [LONG, "ape", "benchvise_x"]
    rows = summary({"db": Counted([1234, 5, 77]), "train": Counted([3, 45678, 9])}, names).splitlines()
    assert LONG in rows[0] and "benchvise_x" in rows[0]
    assert len({len(r) for r in rows}) == 1  # every row as long as the header: the same columns
    for name, i in zip(names, range(3)):
        end = rows[0].index(name) + len(name)  # counts are right-aligned under their name
        for row, counts in zip(rows[1:], ([1234, 5, 77], [3, 45678, 9])):
            assert row[:end].endswith(f" {counts[i]}")


def test_long_object_names_keep_their_columns_in_the_figures_table():
    from tripose.run.outputs import format_table

    names = [LONG, "ape"]
    metrics = {}
    for p in ("test", f"test/obj_{LONG}", "test/obj_ape"):
        metrics.update({f"{p}/classification": 0.5, f"{p}/acc_10": 0.1, f"{p}/acc_20": 0.2, f"{p}/acc_40": 0.4,
                        f"{p}/mean_angle_err": 12.5, f"{p}/n": 10.0})
    rows = format_table(metrics, names).splitlines()
    assert rows[2].startswith(f"{LONG} ") and rows[3].startswith("ape ") and rows[4].startswith("all ")
    assert len({len(r) for r in rows}) == 1
    first = rows[0].index("classification") + len("classification")
    assert all(r[:first].endswith("0.500") for r in rows[2:])  # the figures in the header's columns


# --- own objects: a home folder typed as ~, the view range's keys --------------------------------
def test_a_home_folder_in_a_value_is_expanded(tmp_path):
    from tripose.run.overrides import expand_home

    home = os.path.expanduser("~")
    args = ["data.root=~/cad", "run_dir=~", "~data.crop", "data.root=a~b", "-m"]
    assert expand_home(args) == [f"data.root={home}/cad", f"run_dir={home}", "~data.crop", "data.root=a~b", "-m"]
    # The README's old example, data.root=~/cad, as a shell passes it (the ~ unexpanded): Hydra's
    # lexer refused it; now the folder is the user's.
    env = {**os.environ, "HOME": str(tmp_path)}
    res = subprocess.run([sys.executable, "-m", "tripose.train", "data=meshes", "data.root=~/cad", "--cfg", "job"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stderr
    assert f"root: {tmp_path}/cad" in res.stdout


@pytest.mark.parametrize("overrides, message", [
    (["views.hemisphere=lower"], r"views.hemisphere must be one of \['upper', 'full'\]"),
    (["data=meshes", "data.up_axis=w"], r"data.up_axis must be one of \['z', '-z', 'y', '-y', 'x', '-x'\]"),
    (["data=meshes", "data.up_axis=y", "scenes=cluttered"],
     "scenes=cluttered stands objects on a table by their \\+z, but data.up_axis=y"),
    (["data=meshes", "data.units_check=maybe"], "data.units_check must be true or false, got 'maybe'"),
])
def test_bad_view_range_keys_name_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate(compose(overrides))


def test_predict_ends_an_error_in_one_line(tmp_path):
    import cv2
    import numpy as np

    cv2.imwrite(str(tmp_path / "photo.png"), np.zeros((48, 64, 3), np.uint8))
    res = subprocess.run([sys.executable, "-m", "tripose.predict", f"run_dir={tmp_path / 'nowhere'}",
                          f"image={tmp_path / 'photo.png'}", "K=[50,50,32,24]", "bbox=[1,2,3,4]"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert _last_line(res.stderr) == f"tripose.predict: run_dir {tmp_path / 'nowhere'} does not exist"
