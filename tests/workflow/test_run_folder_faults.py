"""Faults against the run folder: nothing of the user's is lost, and the folder is always a
complete old run or a complete new one (:mod:`wifislam.workflow.run_folder`).

Injected: an exception and a process death (``os._exit``, as SIGKILL leaves it) at every rename
of the commit; real SIGTERM and SIGKILL to a fitting child process; a second process on the same
folder; an ``--out`` on another filesystem; a full disk (a 4 MiB tmpfs, where mounting is
allowed); a resume on other data; stale staging folders.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from wifislam.cli import main
from wifislam.workflow import run_folder
from wifislam.workflow.run_folder import recover, staged_run

FAST = ["--inducing", "15", "--max-iter", "30", "--quiet"]
OLD = {"model.json": "old model", "latent.csv": "old latent", "evaluation.json": "old eval"}
NEW = {"model.json": "new model", "latent.csv": "new latent", "fit.json": "new fit"}


def run(capsys, *argv):
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _content(folder: Path) -> dict:
    """The folder's files (not wifislam's hidden bookkeeping), name -> text."""
    return {p.name: p.read_text() for p in folder.iterdir()
            if not p.name.startswith(".") and p.is_file()}


def _old_run(folder: Path) -> None:
    with staged_run(folder) as stage:
        for name, text in OLD.items():
            (stage / name).write_text(text)
    (folder / "notes.txt").write_text("mine")


def _write_new(folder: Path) -> None:
    with staged_run(folder) as stage:
        for name, text in NEW.items():
            (stage / name).write_text(text)


def _renames_of_a_commit(tmp_path) -> int:
    folder = tmp_path / "count"
    _old_run(folder)
    calls = []
    real = os.replace

    def counting(a, b):
        calls.append((a, b))
        return real(a, b)

    run_folder.os.replace = counting
    try:
        _write_new(folder)
    finally:
        run_folder.os.replace = real
    return len(calls)


@pytest.fixture(scope="module")
def sim_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("faults") / "sim.csv"
    assert main(["simulate", "--out", str(path), "--laps", "1", "--quiet"]) == 0
    return path


@pytest.fixture(scope="module")
def sim2_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("faults2") / "sim2.csv"
    assert main(["simulate", "--out", str(path), "--laps", "1", "--seed", "7", "--quiet"]) == 0
    return path


# ----------------------------------------------------------------------------- the commit
def test_an_exception_at_any_rename_leaves_the_old_or_the_new_run(tmp_path, monkeypatch):
    n = _renames_of_a_commit(tmp_path)
    assert n >= len(OLD) + len(NEW)  # the old run aside, the new in (and atomic writes)
    real = os.replace
    for k in range(1, n + 1):
        folder = tmp_path / f"r{k}"
        _old_run(folder)
        old = _content(folder)
        count = [0]

        def failing(a, b, k=k):
            count[0] += 1
            if count[0] == k:
                raise KeyboardInterrupt  # Ctrl-C between two renames
            return real(a, b)

        monkeypatch.setattr(run_folder.os, "replace", failing)
        with pytest.raises(KeyboardInterrupt):
            _write_new(folder)
        monkeypatch.setattr(run_folder.os, "replace", real)
        recover(folder)  # what the next command does first
        after = _content(folder)
        assert after in (old, {**NEW, "notes.txt": "mine"}), (k, after)
        assert not [p for p in folder.iterdir() if "staging" in p.name or "-old-" in p.name]


KILL_AT = textwrap.dedent("""
    import os, sys
    from pathlib import Path
    from wifislam.workflow import run_folder
    k, folder = int(sys.argv[1]), Path(sys.argv[2])
    real, count = os.replace, [0]
    def dying(a, b):
        count[0] += 1
        if count[0] == k:
            os._exit(137)  # no clean-up of any kind runs, as after SIGKILL
        return real(a, b)
    run_folder.os.replace = dying
    with run_folder.staged_run(folder) as stage:
        for name, text in %r.items():
            (stage / name).write_text(text)
""") % (NEW,)


def test_a_kill_at_any_rename_leaves_the_old_or_the_new_run(tmp_path):
    n = _renames_of_a_commit(tmp_path)
    for k in range(1, n + 1):
        folder = tmp_path / f"k{k}"
        _old_run(folder)
        old = _content(folder)
        res = subprocess.run([sys.executable, "-c", KILL_AT, str(k), str(folder)],
                             capture_output=True, text=True)
        assert res.returncode == 137, res.stderr
        recover(folder)
        after = _content(folder)
        assert after in (old, {**NEW, "notes.txt": "mine"}), (k, after)
        assert not [p for p in folder.iterdir() if "staging" in p.name or "-old-" in p.name]


def test_a_half_committed_folder_is_finished_before_report_reads_it(sim_csv, tmp_path, capsys):
    """A kill after the commit point: the next command (here `report`) sees the new run only."""
    out = tmp_path / "r"
    assert run(capsys, "fit", sim_csv, "--method", "isomap", "--quiet", "--out", out)[0] == 0
    old_model = (out / "model.json").read_text()
    # the state a kill leaves after the journal: the old model aside, the new one not yet in
    script = textwrap.dedent(f"""
        import os
        from pathlib import Path
        from wifislam.workflow import run_folder
        real = os.replace
        def dying(a, b):
            if '.wifislam-staging-' in str(a) and 'model.json' in str(a):
                os._exit(137)
            return real(a, b)
        run_folder.os.replace = dying
        folder = Path({str(out)!r})
        with run_folder.staged_run(folder) as stage:
            for name in ("model.json", "model.npz", "latent.csv", "fit.json"):
                src = folder / name
                (stage / name).write_bytes(src.read_bytes() if name != "model.json"
                                           else src.read_bytes().replace(b'"isomap"', b'"isomap" '))
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert res.returncode == 137, res.stderr
    assert (out / ".wifislam-commit.json").exists() and not (out / "model.json").exists()
    rc, _, err = run(capsys, "report", out)
    assert rc == 0, err
    assert (out / "model.json").read_text() != old_model  # rolled forward to the new run
    assert not (out / ".wifislam-commit.json").exists()


# ----------------------------------------------------------------------------- signals
def _start_fit(sim_csv, out, *extra):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "wifislam", "fit", str(sim_csv), "--out",
                             str(out), "--inducing", "15", "--max-iter", "100000", "--quiet",
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)


def _wait_for(path: Path, proc, timeout=120.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"the fit ended early: {proc.communicate()}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError(f"{path} did not appear in {timeout} s")
        time.sleep(0.1)


def _checkpoint_iterations(out: Path) -> int:
    """The iterations of the run's checkpoint so far (0 while it is being replaced)."""
    try:
        return int(json.loads((out / "checkpoint.json").read_text())["iterations"])
    except (OSError, ValueError, KeyError):
        return 0


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_and_resume_continues(sim_csv, tmp_path, capsys):
    out = tmp_path / "r"
    proc = _start_fit(sim_csv, out, "--checkpoint-every", "0.2")
    _wait_for(out / "checkpoint.json", proc)  # into the iterations (JAX imported, compiled)
    t0 = time.monotonic()  # at least 2 iterations done, so that a --max-iter below them exists
    while _checkpoint_iterations(out) < 2 and proc.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "terminated at iteration" in err and "--resume" in err
    saved = json.loads((out / "checkpoint.json").read_text())
    done = saved["iterations"]
    assert done >= 2
    # a --max-iter below what is done, or other data of the same shape: refused, named
    rc, _, err = run(capsys, "fit", sim_csv, "--inducing", "15", "--max-iter", str(done - 1),
                     "--quiet", "--out", out, "--resume")
    assert rc == 2 and ("--max-iter" in err or "other data" in err)
    rc, _, err = run(capsys, "fit", sim_csv, "--inducing", "15", "--max-iter", str(done + 5),
                     "--quiet", "--out", out, "--resume")
    assert rc == 0, err
    assert json.loads((out / "fit.json").read_text())["iterations"] == done + 5


@pytest.mark.slow
def test_sigkill_loses_at_most_the_checkpoint_interval(sim_csv, tmp_path, capsys):
    out = tmp_path / "r"
    proc = _start_fit(sim_csv, out, "--checkpoint-every", "0.5")
    _wait_for(out / "checkpoint.json", proc)
    proc.kill()  # SIGKILL: no handler runs
    proc.communicate(timeout=30)
    saved = json.loads((out / "checkpoint.json").read_text())
    rc, _, err = run(capsys, "fit", sim_csv, "--inducing", "15", "--max-iter",
                     str(saved["iterations"] + 3), "--quiet", "--out", out, "--resume")
    assert rc == 0, err
    assert not [p for p in out.iterdir() if "staging" in p.name or "-old-" in p.name]


def test_resume_refuses_other_data_of_the_same_shape(sim_csv, tmp_path, capsys, monkeypatch):
    import wifislam.cli._common as common

    out = tmp_path / "r"
    original = common.Progress.__call__

    def interrupting(self, iteration, objective):
        original(self, iteration, objective)
        if self.count >= 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(common.Progress, "__call__", interrupting)
    assert run(capsys, "fit", sim_csv, *FAST, "--out", out)[0] == 130
    monkeypatch.setattr(common.Progress, "__call__", original)
    # the same scans, times and APs, one reading changed by 1 dB
    lines = sim_csv.read_text().splitlines()
    row = next(i for i, line in enumerate(lines) if i > 0 and line.strip())
    head = lines[0].split(",")
    cells = lines[row].split(",")
    col = next(j for j, h in enumerate(head) if "rssi" in h.lower()) if any(
        "rssi" in h.lower() for h in head) else len(cells) - 1
    cells[col] = str(float(cells[col]) - 1.0)
    lines[row] = ",".join(cells)
    other = tmp_path / "sim.csv"  # the same file name, other content
    other.write_text("\n".join(lines) + "\n")
    rc, _, err = run(capsys, "fit", other, *FAST, "--out", out, "--resume")
    assert rc == 2 and "other data" in err
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", out, "--resume")
    assert rc == 0, err


# ----------------------------------------------------------------------------- concurrency
@pytest.mark.slow
def test_a_second_fit_into_the_same_folder_is_refused(sim_csv, tmp_path, capsys):
    out = tmp_path / "new"
    proc = _start_fit(sim_csv, out, "--checkpoint-every", "0")
    try:
        _wait_for(out / ".wifislam.lock", proc)
        time.sleep(0.5)
        rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", out, "--force")
        assert rc == 2 and "another wifislam command is writing" in err
        assert "pid" in err
    finally:
        proc.kill()
        proc.communicate(timeout=30)
    # the holder gone (even killed), the folder is free again
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", out, "--force")
    assert rc == 0, err


# ----------------------------------------------------------------------------- filesystems
def test_out_on_another_filesystem(sim_csv, tmp_path, capsys):
    shm = Path("/dev/shm")
    if not shm.is_dir() or os.stat(shm).st_dev == os.stat(tmp_path).st_dev:
        pytest.skip("no second filesystem (/dev/shm) here")
    target = Path(shm, f"wifislam-test-{os.getpid()}-{time.monotonic_ns()}")
    target.mkdir()
    try:
        link = tmp_path / "elsewhere"
        link.symlink_to(target)
        rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", link)
        assert rc == 0, err
        assert (target / "model.json").is_file()
        rc, _, err = run(capsys, "fit", sim_csv, "--method", "isomap", "--quiet", "--force",
                         "--out", link)
        assert rc == 0, err
        assert json.loads((target / "model.json").read_text())["method"] == "isomap"
    finally:
        shutil.rmtree(target, ignore_errors=True)


@pytest.fixture
def tiny_tmpfs(tmp_path):
    mount = tmp_path / "full"
    mount.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)],
                         capture_output=True)
    if res.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs privileges)")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


def test_a_full_disk_keeps_the_old_run(sim_csv, tiny_tmpfs, capsys):
    out = tiny_tmpfs / "r"
    rc, _, err = run(capsys, "fit", sim_csv, "--method", "isomap", "--quiet", "--out", out)
    assert rc == 0, err
    old = {p.name: p.read_bytes() for p in out.iterdir() if not p.name.startswith(".")}
    filler = tiny_tmpfs / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT)  # fill the disk, then leave 16 KiB free
    try:
        while os.write(fd, b"\0" * 4096):
            pass
    except OSError:
        pass
    finally:
        os.close(fd)
    os.truncate(filler, max(0, filler.stat().st_size - 16 * 1024))
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--force", "--out", out)
    assert rc == 2 and "No space left" in err
    after = {p.name: p.read_bytes() for p in out.iterdir() if not p.name.startswith(".")}
    assert {n: after.get(n) for n in old} == old
    assert not [p for p in out.iterdir() if "staging" in p.name or "-old-" in p.name]


# ----------------------------------------------------------------------------- left-overs
def test_the_next_command_removes_what_a_killed_one_left(sim_csv, tmp_path, capsys):
    out = tmp_path / "r"
    assert run(capsys, "fit", sim_csv, "--method", "isomap", "--quiet", "--out", out)[0] == 0
    stale = out / ".wifislam-staging-deadbeef"
    stale.mkdir()
    (stale / "model.npz").write_bytes(b"half")
    (out / ".wifislam-old-cafebabe").mkdir()
    legacy = tmp_path / ".r.abcd1234.staging"  # an earlier version's, beside the folder
    legacy.mkdir()
    other = tmp_path / ".q.abcd1234.staging"  # another folder's: not touched
    other.mkdir()
    rc, _, err = run(capsys, "report", out)
    assert rc == 0, err
    assert not stale.exists() and not (out / ".wifislam-old-cafebabe").exists()
    assert not legacy.exists() and other.exists()
