"""The README's Python API example runs as written and prints what the README shows."""

import contextlib
import io
from pathlib import Path
import re

README = (Path(__file__).resolve().parent.parent / 'README.md').read_text()


def _section(title: str) -> str:
    match = re.search(rf'^## {re.escape(title)}\n(.*?)(?=^## )', README, re.S | re.M)
    assert match, f'README has no section {title!r}'
    return match.group(1)


def test_python_api_example_runs_as_written(tmp_path, monkeypatch):
    blocks = re.findall(r'```(\w*)\n(.*?)```', _section('Python API'), re.S)
    code = next(text for lang, text in blocks if lang == 'python')
    shown = next(text for lang, text in blocks if lang == 'text')
    monkeypatch.chdir(tmp_path)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, 'README.md', 'exec'), {})
    assert printed.getvalue() == shown
