"""The README's and docs/' code blocks run as written, twice in a row in one folder (as a user runs them again).

In each file, in order, in a fresh folder holding the repository's maps/ (docs/README.md says the same to writers):
- ```python blocks run in one namespace per pass;
- ```shell blocks run line by line through the `mapfly` command (its entry point, in this process); a line ending
  in `# exit N` must exit N, else 0;
- a ```text block right after a ```shell block is what those commands printed: each of its lines is found in their
  output, numbers aside (a line ending in "…" is a beginning);
- a block opened as ```yaml file=NAME is written to NAME first (a scene, a crazyflies.yaml).
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.S | re.M)
EXIT = re.compile(r"#\s*exit\s+(\d+)\s*$")
NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


@dataclass(frozen=True)
class Block:
    kind: str  # python, shell, text, or file (written to `name`)
    text: str
    line: int  # where it starts in its page
    name: str = ""


def blocks(page: Path) -> list[Block]:
    """The blocks of a page that the test runs, writes or checks, in order."""
    source = page.read_text()
    found = []
    for m in FENCE.finditer(source):
        info, line = m.group(1).split(), source.count("\n", 0, m.start()) + 1
        kind = info[0] if info else ""
        files = [word.removeprefix("file=") for word in info[1:] if word.startswith("file=")]
        if files:
            found.append(Block("file", m.group(2), line, files[0]))
        elif kind in ("python", "shell", "text"):
            found.append(Block(kind, m.group(2), line))
    return found


def _plain(line: str) -> str:
    return " ".join(NUMBER.sub("N", line).split())


def _realtime(page: Path) -> bool:
    return any("--sim" in b.text or "sim=True" in b.text for b in blocks(page) if b.kind in ("shell", "python"))


def _params() -> list[object]:
    return [pytest.param(p, id=p.relative_to(ROOT).as_posix(), marks=[pytest.mark.realtime] if _realtime(p) else [])
            for p in PAGES]


def _run_shell(block: Block, page: Path) -> str:
    """Each command of a ```shell block through `mapfly`'s own entry point (in this process, in the page's folder:
    the interpreter's start-up is not what a page shows); what they printed (stdout and stderr)."""
    from mapfly.cli import main

    printed = []
    for k, raw in enumerate(block.text.splitlines()):
        words = shlex.split(raw, comments=True)
        if not words:
            continue
        where = f"{page.name}:{block.line + 1 + k}"
        assert words[0] == "mapfly", f"{where}: a shell block holds mapfly commands only: {raw}"
        code = int(m.group(1)) if (m := EXIT.search(raw)) else 0
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                got = main(words[1:])
            except SystemExit as done:  # --help, as argparse ends it
                got = int(done.code or 0)
        assert got == code, f"{where}: {raw}\nexit {got}\n{out.getvalue()}\n{err.getvalue()}"
        printed += [out.getvalue(), err.getvalue()]
    return "\n".join(printed)


def _check_printed(block: Block, page: Path, printed: str) -> None:
    """Each line of a ```text block (numbers aside) is in what the shell block before it printed."""
    seen = [_plain(line) for line in printed.splitlines()]
    for k, line in enumerate(block.text.splitlines()):
        want = _plain(line.removesuffix("…"))
        if want and not any(s.startswith(want) if line.endswith("…") else want in s for s in seen):
            pytest.fail(f"{page.name}:{block.line + 1 + k}: not printed: {line}\nprinted:\n{printed}")


def run_page(page: Path, folder: Path) -> None:
    namespace: dict[str, object] = {}
    printed: str | None = None
    for block in blocks(page):
        if block.kind == "file":
            (folder / block.name).write_text(block.text)
        elif block.kind == "python":
            exec(compile("\n" * block.line + block.text, str(page), "exec"), namespace)
        elif block.kind == "shell":
            printed = _run_shell(block, page)
            continue
        elif block.kind == "text" and printed is not None:
            _check_printed(block, page, printed)
        printed = None


def test_the_pages_have_blocks_to_run() -> None:
    assert len(PAGES) >= 2
    for page in PAGES:
        if page.name == "README.md" and page.parent.name == "docs":
            continue  # the index and its rules
        assert any(b.kind in ("python", "shell") for b in blocks(page)), f"{page}: nothing runs"


def test_a_text_block_that_was_not_printed_fails(tmp_path: Path) -> None:
    """The check of shown output is not vacuous."""
    page = tmp_path / "page.md"
    page.write_text("```shell\nmapfly --help\n```\n```text\nusage: mapfly [-h] COMMAND ...\n```\n")
    run_page(page, tmp_path)
    page.write_text("```shell\nmapfly --help\n```\n```text\nusage: mapfly flies itself\n```\n")
    with pytest.raises(pytest.fail.Exception, match="not printed"):
        run_page(page, tmp_path)


@pytest.mark.parametrize("page", _params())
def test_page_runs_twice(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "maps").symlink_to(ROOT / "maps")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("COLUMNS", "100")
    for _ in range(2):
        run_page(page, tmp_path)
