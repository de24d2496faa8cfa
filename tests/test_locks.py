"""roser_lib.locks: one writer per folder, stale locks of dead processes taken over."""
import json
import socket
import subprocess
import sys

import pytest

from roser_lib.locks import LockedError, RunLock, read_lock

HOLD = ("import sys; from roser_lib.locks import RunLock\n"
        "with RunLock(sys.argv[1]):\n"
        "    print('held', flush=True); sys.stdin.read()\n")


def test_a_second_process_fails_clearly_while_the_first_holds_the_lock(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert read_lock(tmp_path / ".lock")["pid"] == holder.pid
        second = subprocess.run([sys.executable, "-c", HOLD, str(tmp_path)], stdin=subprocess.DEVNULL,
                                capture_output=True, text=True, timeout=60)
        assert second.returncode != 0 and "held" not in second.stdout
        assert "LockedError" in second.stderr and str(tmp_path / ".lock") in second.stderr
        assert f"process {holder.pid}" in second.stderr
    finally:
        holder.communicate("", timeout=60)
    assert holder.returncode == 0
    assert not (tmp_path / ".lock").exists()  # released on exit
    with RunLock(tmp_path):  # and free again
        pass


def test_a_stale_lock_of_a_dead_process_is_reported_and_taken_over(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    (tmp_path / ".lock").write_text(json.dumps({"pid": pid, "host": socket.gethostname(), "started": "then"}))
    with pytest.warns(UserWarning, match=f"dead process {pid}"):
        with RunLock(tmp_path) as lock:
            assert read_lock(lock.path)["pid"] != pid
    assert not (tmp_path / ".lock").exists()


def test_a_lock_from_another_host_is_never_taken(tmp_path):
    (tmp_path / ".lock").write_text(json.dumps({"pid": 1, "host": "elsewhere.invalid", "started": "then"}))
    with pytest.raises(LockedError, match="host elsewhere.invalid"):
        RunLock(tmp_path).acquire()
    assert (tmp_path / ".lock").exists()


def test_the_lock_is_released_when_the_block_raises(tmp_path):
    with pytest.raises(KeyError):
        with RunLock(tmp_path / "new"):
            raise KeyError("boom")
    assert not (tmp_path / "new" / ".lock").exists()
    lock = RunLock(tmp_path)
    with lock:
        with pytest.raises(LockedError, match="this host"):  # same process, second holder
            RunLock(tmp_path).acquire()
    assert not lock.held
