"""Progress output: a bar on a terminal, a few plain lines in a log."""

import io

from cosim.run.progress import PlainProgress, progress


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_a_log_gets_a_few_plain_lines():
    out = io.StringIO()
    ticks = iter(range(10_000))
    bar = PlainProgress(1000, "sweep", "run", file=out, clock=lambda: float(next(ticks)))
    for _ in range(1000):
        bar.update()
    bar.close()
    bar.close()                                # idempotent
    text = out.getvalue()
    assert "\r" not in text
    # the clock is read at the start and once per line: 0, then 1 s per line
    assert text.splitlines() == ["sweep: 250/1000 runs (25 %), 1.0 s",
                                 "sweep: 500/1000 runs (50 %), 2.0 s",
                                 "sweep: 750/1000 runs (75 %), 3.0 s",
                                 "sweep: 1000/1000 runs (100 %), 4.0 s"]


def test_resumed_work_counts_from_its_start():
    out = io.StringIO()
    bar = PlainProgress(8, "sweep", "run", initial=6, file=out, clock=lambda: 0.0)
    bar.update(2)
    bar.close()
    assert out.getvalue().splitlines() == ["sweep: 8/8 runs (100 %), 0.0 s"]


def test_choice_follows_the_stream():
    assert isinstance(progress(10, "x", "step", file=io.StringIO()), PlainProgress)
    bar = progress(10, "x", "step", file=_Tty())
    assert type(bar).__name__ == "tqdm"
    bar.close()


def test_stages_are_named():
    out = io.StringIO()
    with PlainProgress(2, "demo", "job", file=out, clock=lambda: 0.0) as bar:
        bar.set_postfix_str("design")
        bar.update()
        bar.set_postfix_str("figures")
        bar.update()
    assert out.getvalue().splitlines() == ["demo: design (0/2 jobs done)",
                                           "demo: 1/2 jobs (50 %), 0.0 s",
                                           "demo: figures (1/2 jobs done)",
                                           "demo: 2/2 jobs (100 %), 0.0 s"]
