"""The README's tour is run: every console block's commands, and their printed numbers compared.

Each ```console block of the "A short tour" section is one test. Its ``$ camoptics ...`` lines
are run in order, in one working folder shared by the whole tour (``data/`` is the bundled data,
``../shared/data`` the real public sets), through bash for the expansion of variables, globs and
quotes and then in-process through :func:`camoptics.cli.main`. Every line the README shows under
a command must appear in what the command printed, in the same order, with the same words and
the same numbers at the precision the README prints them:

- ``...`` in a README line stands for any text;
- text after ``  #`` on an output line is a comment, not output;
- ``$ NAME=value`` sets a variable for the later commands of the tour; ``$ tail``/``$ cat``
  lines run in bash and are compared the same way; other commands (``pip``, ``dask``) are not
  run.

A command that reads ``../shared/data`` is skipped, with the reason, when that folder is absent,
and so is the rest of its block (later commands use its outputs).
"""

from __future__ import annotations

import math
import os
import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.conftest import ROOT, SHARED_DATA

README = ROOT / "README.md"
_NUM = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


@dataclass
class Command:
    line: int
    text: str
    expected: list[str] = field(default_factory=list)


@dataclass
class Block:
    heading: str
    line: int
    commands: list[Command]

    @property
    def name(self) -> str:
        return f"L{self.line}-" + re.sub(r"\W+", "-", self.heading.lower()).strip("-")


def _tour_blocks() -> list[Block]:
    lines = README.read_text(encoding="utf-8").splitlines()
    start = next(i for i, s in enumerate(lines) if s.startswith("## A short tour"))
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("## "))
    blocks: list[Block] = []
    heading = "tour"
    i = start
    while i < end:
        s = lines[i]
        if s.startswith("### "):
            heading = s[4:]
        if s.strip() == "```console":
            j = i + 1
            cmds: list[Command] = []
            while j < end and lines[j].strip() != "```":
                t = lines[j]
                if t.startswith("$ "):
                    text, k = t[2:], j
                    while text.rstrip().endswith("\\"):  # continuation lines
                        k += 1
                        text = text.rstrip()[:-1] + " " + lines[k].strip()
                    cmds.append(Command(j + 1, _strip_comment(text)))
                    j = k
                elif cmds and t.strip():
                    cmds[-1].expected.append(t)
                j += 1
            blocks.append(Block(heading, i + 1, cmds))
            i = j
        i += 1
    return blocks


def _strip_comment(text: str) -> str:
    """A command line without its trailing ``# comment`` (a ``#`` after a blank, outside quotes)."""
    quote = ""
    for i, c in enumerate(text):
        if quote:
            quote = "" if c == quote else quote
        elif c in "'\"":
            quote = c
        elif c == "#" and i > 0 and text[i - 1].isspace():
            return text[:i].rstrip()
    return text


_ATOM = re.compile(rf"\.\.\.|{_NUM.pattern}|\S")


def _atoms(text: str) -> list[str]:
    """Numbers and single characters, whitespace dropped: tables may wrap at any width."""
    return _ATOM.findall(text)


def _same(e: str, a: str) -> bool:
    """One atom of the README against one of the output (numbers at the README's precision)."""
    if not _NUM.fullmatch(e):
        return e == a
    if not _NUM.fullmatch(a):
        return False
    fe, fa = float(e), float(a)
    if "e" in e.lower():
        digits = len(e.lower().split("e")[0].split(".")[-1]) if "." in e else 0
        return math.isclose(fe, fa, rel_tol=0.5 * 10**-digits * 1.0001)
    decimals = len(e.split(".")[1]) if "." in e else 0
    return abs(fe - fa) <= 0.5 * 10**-decimals * (1 + 1e-9) + 1e-12


def _find(exp: list[str], out: list[str], start: int) -> int | None:
    """End index in ``out`` of the first match of ``exp`` at or after ``start`` (``...`` = any run)."""

    def match_at(i: int, j: int) -> int | None:
        while j < len(exp):
            if exp[j] == "...":
                if j + 1 == len(exp):  # a trailing "..." consumes nothing: the next line goes on here
                    return i
                for k in range(i, len(out) + 1):
                    end = match_at(k, j + 1)
                    if end is not None:
                        return end
                return None
            if i >= len(out) or not _same(exp[j], out[i]):
                return None
            i, j = i + 1, j + 1
        return i

    for s in range(start, len(out) - len([a for a in exp if a != "..."]) + 1):
        end = match_at(s, 0)
        if end is not None:
            return end
    return None


def _check_output(cmd: Command, printed: str) -> list[str]:
    """README lines under ``cmd`` not found, in order, in what it printed (numbers included)."""
    out = _atoms(printed)
    problems = []
    pos = 0
    for line in cmd.expected:
        exp = _atoms(re.sub(r"\s{2,}#\s.*$", "", line))
        if not exp:
            continue
        end = _find(exp, out, pos)
        if end is None:
            near = _find([a for a in exp if not _NUM.fullmatch(a)][:12], [a for a in out if not _NUM.fullmatch(a)], 0)
            why = "the numbers differ" if near is not None else "not in the output"
            problems.append(f"{line.strip()!r}: {why}")
        else:
            pos = end
    return problems


BLOCKS = _tour_blocks()


@pytest.fixture(scope="module")
def tour_dir(tmp_path_factory):
    """The tour's working folder: data/ is the bundled data, ../shared/data the real sets."""
    base = tmp_path_factory.mktemp("tour")
    work = base / "work"
    work.mkdir()
    (work / "data").symlink_to(ROOT / "data", target_is_directory=True)
    if SHARED_DATA.is_dir():
        (base / "shared").mkdir()
        (base / "shared" / "data").symlink_to(SHARED_DATA, target_is_directory=True)
    return {"dir": work, "env": {}}


def _argv(text: str, env: dict[str, str], cwd: Path) -> list[str]:
    """The argument vector bash makes of a command line (variables, globs, quotes)."""
    proc = subprocess.run(["bash", "-c", f'printf "%s\\0" {text}'], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, **env}, check=True)  # fmt: skip
    return proc.stdout.split("\0")[:-1]


def test_the_tour_has_console_blocks():
    assert len(BLOCKS) >= 10 and sum(len(b.commands) for b in BLOCKS) >= 40


@pytest.mark.slow
@pytest.mark.parametrize("block", BLOCKS, ids=[b.name for b in BLOCKS])
def test_readme_block(block: Block, tour_dir, run_cli, monkeypatch) -> None:
    work: Path = tour_dir["dir"]
    env: dict[str, str] = tour_dir["env"]
    monkeypatch.chdir(work)
    monkeypatch.setenv("COLUMNS", "100")
    monkeypatch.setenv("TMPDIR", str(work))
    problems: list[str] = []
    ran = 0
    for cmd in block.commands:
        text = cmd.text.strip()
        if "../shared/data" in text or "$D" in text:
            if not SHARED_DATA.is_dir():
                pytest.skip(f"README line {cmd.line} reads ../shared/data, which is absent here")
        m = re.fullmatch(r"(\w+)=(\S+)", text)
        if m:
            env[m.group(1)] = m.group(2)
            continue
        word = text.split()[0]
        if word in ("tail", "cat", "head", "ls"):
            proc = subprocess.run(["bash", "-c", text], capture_output=True, text=True, cwd=work,
                                  env={**os.environ, **env}, check=False)  # fmt: skip
            printed = proc.stdout + proc.stderr
        elif word == "camoptics":
            code, out, err = run_cli(*_argv(text, env, work)[1:])
            printed = out + err
            if code != 0 and not any("error" in e for e in cmd.expected):
                problems.append(f"README line {cmd.line}: `{text}` exited {code}: {err.strip()[-300:]}")
                continue
        else:
            continue  # pip, dask: set-up commands, not run here
        ran += 1
        problems += [f"README line {cmd.line} ({text[:60]}): {p}" for p in _check_output(cmd, printed)]
    assert not problems, "\n".join(problems)
    assert ran or not block.commands, "nothing in this block was run"


# --- the README's Python examples and its test command -------------------------------------------


def _python_blocks() -> list[tuple[int, str]]:
    lines = README.read_text(encoding="utf-8").splitlines()
    blocks, i = [], 0
    while i < len(lines):
        if lines[i].strip() == "```python":
            j = next(k for k in range(i + 1, len(lines)) if lines[k].strip() == "```")
            blocks.append((i + 1, "\n".join(lines[i + 1 : j]) + "\n"))
            i = j
        i += 1
    return blocks


PYTHON_BLOCKS = _python_blocks()


def test_the_readme_has_python_blocks() -> None:
    assert len(PYTHON_BLOCKS) >= 2


@pytest.mark.parametrize(("line", "code"), PYTHON_BLOCKS, ids=[f"L{n}" for n, _ in PYTHON_BLOCKS])
def test_readme_python_block(line: int, code: str) -> None:
    """A block of ``>>>`` lines is a doctest (``...`` = any text); any other block must run."""
    import doctest

    import numpy as np

    if code.lstrip().startswith(">>>"):
        test = doctest.DocTestParser().get_doctest(code, {}, f"README.md:{line}", str(README), line)
        runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
        report: list[str] = []
        with np.printoptions(legacy=False):  # importing colour-science switches it to 1.13
            runner.run(test, out=report.append)
        assert runner.summarize(verbose=False).failed == 0, "".join(report)
    else:
        exec(compile(code, f"README.md:{line}", "exec"), {"__name__": "readme"})


def test_ci_runs_the_readme_test_command() -> None:
    """.ci/run runs the README's test command verbatim, and it installs the docs extra (so the
    documentation build of tests/test_docs.py runs in CI instead of skipping)."""
    text = README.read_text(encoding="utf-8")
    command = re.search(r"Install and run the tests:\n\n```sh\n(.+)\n```", text)
    assert command, "the README's test command is missing"
    assert "docs" in re.search(r"\[([\w,]+)\]", command.group(1)).group(1).split(",")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert command.group(1) in ci, ".ci/run does not run the README's test command"
