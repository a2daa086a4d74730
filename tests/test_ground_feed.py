"""The source's stream feed: a master on the grid is served every block; one off it backs off."""

import numpy as np

from cosim.core.ground import SOURCE_ROWS, Sine
from cosim.core.ground_feed import FIRST_ROWS, MAX_SKIP, StreamFeed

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


def _end(k):
    """The end of step ``k`` as the masters compute it: ``(t0 + k h) + h``."""
    return k * H + H if k >= 0 else 0.0


def _served(feed, sig, k, blocks):
    """The key counts of ``blocks`` streams from the end of step ``k - 1``, each run to
    its end by the binary, then a step in Python; and the step after them."""
    sizes = []
    for _ in range(blocks):
        program = feed.program(sig, _end(k - 1), H)
        assert program is not None
        keys = program.constants["keys"]
        assert keys[0] == _end(k - 1)
        sizes.append(keys.size)
        k += keys.size                      # the binary ran the block, Python the step after
    return sizes, k


def test_a_master_on_the_grid_gets_a_stream_every_block():
    """After a served block the next Python step starts at its last key: the feed
    builds the next stream at once (the one evaluated ahead), never backing off; each
    block twice the last, up to SOURCE_ROWS, and every row evaluated once."""
    feed, sig = StreamFeed(0.0), _signal()
    sizes, _ = _served(feed, sig, 0, 6)
    assert sizes == [FIRST_ROWS, 2 * FIRST_ROWS, 4 * FIRST_ROWS] + [SOURCE_ROWS] * 3
    assert SOURCE_ROWS == 8 * FIRST_ROWS and feed._skip == 0
    feed._ahead["thread"].join()
    # the blocks, and the one ahead: none evaluated twice (each stream was the one ahead)
    assert Counted.rows == sum(sizes) + SOURCE_ROWS


def test_a_stream_that_does_not_continue_starts_small():
    """A master that goes back to an earlier point (a restored state) gets streams of
    FIRST_ROWS, not a growing block per step."""
    feed, sig = StreamFeed(0.0), _signal()
    _, k = _served(feed, sig, 0, 3)
    assert feed.program(sig, _end(k - 1), H).constants["keys"].size == SOURCE_ROWS
    for _ in range(4):                      # one step, then back to its start each time
        assert feed.program(sig, _end(k), H).constants["keys"].size == FIRST_ROWS
        assert feed.program(sig, _end(k - 1), H).constants["keys"].size == FIRST_ROWS
    # the last of them run to its end: then on, growing again
    sizes, _ = _served(feed, sig, k + FIRST_ROWS, 3)
    assert sizes == [FIRST_ROWS, 2 * FIRST_ROWS, 4 * FIRST_ROWS]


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
    # a try: a stream of FIRST_ROWS and the one ahead (FIRST_ROWS, 2 FIRST_ROWS the first)
    assert Counted.rows <= FIRST_ROWS * (2 * built + 1)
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
