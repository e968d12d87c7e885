import io

from cli import progress
from cli.progress import progress_bar


def test_progress_into_a_log_is_whole_lines_and_says_the_end_once(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(progress.sys, "stderr", log)
    clock = iter(range(0, 1000, 20))
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    with progress_bar(4, False, "episode", "study") as bar:
        for _ in range(4):
            bar.update(1)
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert lines[-1].startswith("study: 4/4 episodes in ") and lines[-1].endswith(" s")
    assert sum("4/4" in line for line in lines) == 1
    assert lines[:-1] and all(line.startswith("study: ") for line in lines[:-1])


def test_no_progress_prints_nothing(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(progress.sys, "stderr", log)
    with progress_bar(3, True, "demo", "eval") as bar:
        bar.update(3)
    assert log.getvalue() == ""
