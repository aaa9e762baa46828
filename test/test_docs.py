"""
The repository's own docs: their links resolve and their examples match the code.

Nothing in them refers to files outside the repository.
"""

import ast
import contextlib
import io
from pathlib import Path
import re
import subprocess

import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent
DOCS = [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md'))]
# spelled in two pieces, so that this file does not name them itself
OUTSIDE = ('../' + 'shared', 'shared/' + 'reference')
NOT_SCANNED = {'.git', '.venv', '__pycache__', '.pytest_cache', 'build', 'dist'}
FENCE = re.compile(r'^```.*?^```[^\n]*$', re.S | re.M)
LINK = re.compile(r'!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)')
SCHEME = re.compile(r'^[a-zA-Z][a-zA-Z0-9+.-]*:')


def _prose(path: Path) -> str:
    """Return the markdown of ``path`` without its fenced code blocks and inline code."""
    return re.sub(r'`[^`\n]*`', '', FENCE.sub('', path.read_text()))


def _code_blocks(path: Path, lang: str) -> list[str]:
    return re.findall(rf'^```{lang}\n(.*?)^```', path.read_text(), re.S | re.M)


def _anchors(path: Path) -> set[str]:
    """Return GitHub's anchors of the headings of markdown file ``path``."""
    headings = re.findall(r'^#{1,6}\s+(.+?)\s*#*$', FENCE.sub('', path.read_text()), re.M)
    return {re.sub(r'[^\w\- ]', '', h.strip().lower()).replace(' ', '-') for h in headings}


def _repository_files() -> list[Path]:
    """Return the files of the repository: git's (tracked and new, not ignored), else the tree."""
    try:
        names = subprocess.run(['git', 'ls-files', '-co', '--exclude-standard', '-z'], cwd=REPO,
                               capture_output=True, check=True).stdout.decode().split('\0')
        files = [REPO / name for name in names if name]
    except (OSError, subprocess.CalledProcessError):
        files = [p for p in REPO.rglob('*')
                 if not NOT_SCANNED & set(p.relative_to(REPO).parts)
                 and not p.parts[-2].endswith('.egg-info')]
    return [p for p in files if p.is_file()]


@pytest.mark.parametrize('doc', DOCS, ids=lambda p: p.name)
def test_relative_links_point_to_existing_files(doc):
    broken = []
    for target in LINK.findall(_prose(doc)):
        if SCHEME.match(target):
            continue                                    # a URL: not the repository's
        path, _, anchor = target.partition('#')
        linked = (doc.parent / path).resolve() if path else doc
        if not linked.exists():
            broken.append(target)
        elif anchor and linked.suffix == '.md' and anchor not in _anchors(linked):
            broken.append(f'{target} (no such heading)')
    assert not broken, f'{doc.name}: broken links {broken}'


def test_readme_links_the_docs():
    targets = set(LINK.findall(_prose(REPO / 'README.md')))
    assert {'docs/model.md', 'docs/bag-contract.md'} <= targets


def test_nothing_refers_outside_the_repository():
    found = []
    for path in _repository_files():
        data = path.read_bytes()
        if b'\0' in data:
            continue                                    # binary
        for number, line in enumerate(data.decode(errors='replace').splitlines(), start=1):
            if any(text in line for text in OUTSIDE):
                found.append(f'{path.relative_to(REPO)}:{number}')
    assert not found, f'references to files outside the repository: {found}'


def test_bag_contract_config_is_what_the_controller_publishes():
    from friction_arm.model.controller import ControllerSettings

    block, = _code_blocks(REPO / 'docs' / 'bag-contract.md', 'yaml')
    doc = yaml.safe_load(block)
    assert isinstance(doc.pop('stamp'), float)
    assert doc == ControllerSettings().as_config()


def test_bag_contract_python_example_runs(tmp_path, monkeypatch):
    """
    The example writes a bag that reads back as written, and prints the gains' poles.

    The poles printed are the eigenvalues of A + B N for the study's gains, computed here
    by numpy (the reader computes them from the config's gains in closed form); the samples
    and torques read back are the example's own arrays.
    """
    from friction_arm.bags import read_bag
    from friction_arm.model.controller import ControllerSettings

    code, = _code_blocks(REPO / 'docs' / 'bag-contract.md', 'python')
    monkeypatch.chdir(tmp_path)
    printed, names = io.StringIO(), {}
    with contextlib.redirect_stdout(printed):
        exec(compile(code, 'bag-contract.md', 'exec'), names)
    real, imag = ast.literal_eval(printed.getvalue().strip())
    settings = ControllerSettings()
    arm, (n1, n2) = settings.params, settings.gains.N
    pole = np.linalg.eigvals([[0.0, 1.0], [n1 / arm.J, (n2 - arm.D) / arm.J]])[0]
    assert (real, abs(imag)) == pytest.approx((pole.real, abs(pole.imag)), rel=1e-12)
    data = read_bag(tmp_path / 'my-bag')
    np.testing.assert_array_equal(data.x1, names['x1'])
    np.testing.assert_array_equal(data.torque, -0.1 * names['x1'])
    np.testing.assert_allclose(data.t, names['t'], rtol=0, atol=1e-9)
