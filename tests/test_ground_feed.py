"""The source's stream feed: a master on the grid is served every block; one off it backs off."""

import numpy as np

from cosim.core.ground import SOURCE_ROWS, Sine
from cosim.core.ground_feed import MAX_SKIP, StreamFeed

H = 2.5e-4


class Counted(Sine):
    """A sine that counts the rows it is asked for."""

    rows = 0

    def stream_rows(self, keys):
        Counted.rows += len(keys)
        return super().stream_rows(keys)


def _signal():
    Counted.rows = 0
    return Counted([1e-3] * 6, [2.0] * 6)


def test_a_master_on_the_grid_gets_a_stream_every_block():
    """After a served block the next Python step starts at its last key: the feed
    builds the next stream at once (the one evaluated ahead), never backing off."""
    feed, sig, t, built = StreamFeed(0.0), _signal(), 0.0, 0
    for _ in range(5):
        program = feed.program(sig, t, H)
        assert program is not None
        built += 1
        keys = program.constants["keys"]
        assert keys[0] == t and keys.size == SOURCE_ROWS
        t = keys[-1] + H                    # the binary ran the block, Python the step after
    assert built == 5 and feed._skip == 0


def test_python_steps_on_the_keys_keep_their_stream():
    """Steps taken in Python that end on the stream's keys (no binary, or a program
    withdrawn) are a master on the grid: the stream is built again each time."""
    feed, sig = StreamFeed(0.0), _signal()
    for k in range(50):
        t = (k - 1) * H + H if k else 0.0    # a step's end as the masters compute it
        assert feed.program(sig, t, H) is not None, k
    assert feed._skip == 0


def test_a_master_off_the_grid_is_not_charged_a_block_per_step():
    """Every step in Python (the stream's keys missed): the feed tries again after 1, 2,
    4, ... steps, at most MAX_SKIP, so the rows evaluated stay a small multiple of the
    steps taken instead of two blocks a step."""
    feed, sig = StreamFeed(0.0), _signal()
    n, built = 20_000, 0
    for k in range(n):
        t = k * H + (1e-10 if k % 2 else 0.0)   # a master whose times are not the keys
        built += feed.program(sig, t, H) is not None
    # tries at steps 0, 2, 5, 10, ... : about log2(MAX_SKIP) + 2 tries, then one per MAX_SKIP
    assert built <= np.log2(MAX_SKIP) + 2 + n / MAX_SKIP
    assert Counted.rows <= 2 * SOURCE_ROWS * built
    # 20 000 steps: about 3 rows a step (mostly the first doublings), where a block a
    # step would be 2 x 1024
    assert Counted.rows / n <= 4
    assert feed._skip == MAX_SKIP


def test_a_served_stream_ends_the_back_off():
    feed, sig = StreamFeed(0.0), _signal()
    for k in range(40):                     # off the grid: backing off
        feed.program(sig, k * H + (1e-10 if k % 2 else 0.0), H)
    assert feed._skip > 1
    t = 40 * H
    while (program := feed.program(sig, t, H)) is None:
        t += H
    t = program.constants["keys"][-1] + H     # this one was served
    assert feed.program(sig, t, H) is not None and feed._skip == 0
