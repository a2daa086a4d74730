"""The Ctrl-C tests' child starts with SIGINT at its default, whatever this process holds."""

import ctypes
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from .terminal import foreground, sigint_state

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

_CHILD = ("import signal, sys; from tests.terminal import sigint_state; "
          "print(sigint_state(), signal.getsignal(signal.SIGINT) is signal.default_int_handler)")


def _child_state(start):
    p = start([sys.executable, "-c", _CHILD], stdout=subprocess.PIPE, text=True,
              cwd=ROOT)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 0
    return out.strip()


@pytest.mark.parametrize("held", ["ignored", "blocked"])
def test_a_child_gets_sigint_back_whatever_this_process_held(held):
    """An ignored SIGINT (a background job of a non-interactive shell; here set by C
    code, behind Python's record) or a blocked one is inherited by a plain Popen, and
    the child never sees Ctrl-C; foreground() resets this thread first, so the child
    holds Python's own handler."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.signal.restype = ctypes.c_void_p
    libc.signal.argtypes = [ctypes.c_int, ctypes.c_void_p]
    try:
        if held == "ignored":
            libc.signal(signal.SIGINT, 1)           # SIG_IGN, behind Python's back
            assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        else:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        assert sigint_state()[held]
        plain = _child_state(lambda cmd, **kw: subprocess.Popen(cmd, **kw))
        assert f"'{held}': True" in plain, plain    # the defect the helper is for
        with pytest.warns(UserWarning, match=f"had SIGINT .*'{held}': True"):
            fixed = _child_state(foreground)
        assert fixed == "{'ignored': False, 'blocked': False, 'caught': True} True", fixed
        assert not sigint_state()["ignored"] and not sigint_state()["blocked"]
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        signal.signal(signal.SIGINT, signal.default_int_handler)
