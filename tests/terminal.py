"""A command started as a terminal starts a foreground job, for the Ctrl-C tests."""

import os
import signal
import subprocess
import threading
import warnings

__all__ = ["foreground", "sigint_state"]


def sigint_state(pid: int | None = None, tid: int | None = None) -> dict:
    """SIGINT in ``/proc``: ignored, blocked (by the thread), caught; of this thread by
    default. ``/proc``, not ``signal.getsignal``: C code can change the disposition
    without Python's record changing, and a child inherits the real one."""
    if pid is None:
        pid, tid = os.getpid(), threading.get_native_id()
    path = f"/proc/{pid}/task/{tid or pid}/status"
    bit = 1 << (signal.SIGINT - 1)
    masks = {}
    with open(path) as fh:
        for line in fh:
            key, _, value = line.partition(":")
            masks[key] = value
    return {name: bool(int(masks[key], 16) & bit)
            for name, key in (("ignored", "SigIgn"), ("blocked", "SigBlk"), ("caught", "SigCgt"))}


def foreground(cmd, **kwargs) -> subprocess.Popen:
    """``Popen(cmd)`` in a session of its own, with SIGINT neither ignored nor blocked,
    as an interactive shell starts a foreground job.

    A child inherits an ignored or blocked SIGINT (across exec, and Python keeps it so),
    and would then never see Ctrl-C. The test run itself can hold one: a non-interactive
    shell starts its background jobs (``./run test &``) with SIGINT ignored, and every
    process under them inherits that (said as a warning). Here the state is reset in this
    thread first (no ``preexec_fn``, which is unsafe with threads), and the child starts
    from it."""
    if os.path.exists("/proc/self/task"):
        state = sigint_state()
        if state["ignored"] or state["blocked"]:
            warnings.warn(f"this test process had SIGINT {state} before starting {cmd[:4]}; "
                          "reset to Python's handler, unblocked", stacklevel=2)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGINT, signal.default_int_handler)
    return subprocess.Popen(cmd, start_new_session=True, **kwargs)
