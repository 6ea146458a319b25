"""The documentation cannot rot: README.md and docs/*.md, checked as a reader would use them.

- Every ```python block runs, the blocks of a page one after the other in one temporary folder whose
  build/ holds the FMUs the suite built (`build/ContinuumArm.fmu`, `build/Payload.fmu`) and whose
  .venv is this interpreter's environment, as the pages assume (they run from the repository root).
- Every ```sh / ```bash block is run there when all its commands are fast ones (FAST), else each of
  its commands is checked: its program exists (a make target, a `continuum-arm` subcommand, a module
  with a command line, a script), every option it uses is in that program's --help, and every file it
  reads exists, is written by a command shown before it on the page, or is one the page says how to
  make (USER_FILES).
- The variables table of docs/fmu.md is `markdown_table(3)`, the README stays a ten-minute read
  (MAX_README_BYTES), no page cites an issue number, and `mkdocs build --strict` builds the site.

As a script, ``python tests/end_to_end/test_docs.py --write-tables`` rewrites the variables table of docs/fmu.md.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import runpy
import shlex
import subprocess
import sys
import warnings
from dataclasses import dataclass
from functools import cache
from importlib import metadata
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PAGES = [REPO / "README.md"] + sorted((REPO / "docs").glob("*.md"))
MAX_README_BYTES = 10_000
BLOCK_TIMEOUT = 120            # s, one block (the Ecos program's run is the slowest, a few seconds)
TABLE_BEGIN, TABLE_END = "<!-- BEGIN markdown_table(3) -->", "<!-- END markdown_table(3) -->"

# Commands run as written (each a regular expression matched at the start of a command).
FAST = (r"cat > build/", r"ECOS_BIN=\$\(", r'chmod \+x "\$ECOS_BIN/', r'\(cd build && "\$ECOS_BIN/ecos" simulate ',
        r".venv/bin/python -c ", r"\S+ --help$")
# Options whose value a command writes, not reads.
OUTPUT_OPTIONS = {"-o", "--output", "--results", "--out", "--figure", "--cache-dir", "--site-dir", "--write"}
# Files a page's commands read that the reader brings; the page must say how to make each (the text).
USER_FILES = {
    "lab/step_p*.csv": "`.venv/bin/continuum-arm identify-demo`",
}
OPTION = re.compile(r"^--?[A-Za-z][\w-]*")
ISSUE = re.compile(r"\b(?:issues?|PR)\s*#?\d+", re.IGNORECASE)


@dataclass(frozen=True)
class Block:
    page: Path
    line: int          # 1-based line of the opening fence
    lang: str
    text: str

    def __str__(self) -> str:
        return f"{self.page.relative_to(REPO)}:{self.line} ({self.lang})"


def blocks(page: Path) -> list[Block]:
    """The fenced code blocks of a Markdown page, in order."""
    found, lines, k = [], page.read_text(encoding="utf-8").splitlines(), 0
    while k < len(lines):
        m = re.match(r"^(`{3,})(\w*)\s*$", lines[k])
        if m:
            end = next(j for j in range(k + 1, len(lines)) if lines[j].strip() == m.group(1))
            found.append(Block(page, k + 1, m.group(2), "\n".join(lines[k + 1:end]) + "\n"))
            k = end
        k += 1
    return found


def _scan(line: str) -> tuple[str | None, int]:
    """(the quote left open at the end of `line`, the index where its comment starts, else len(line))."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return None, i
    return quote, len(line)


def commands(text: str) -> list[str]:
    """The commands of a shell block as a shell reads them: continuation lines and open quotes joined, a
    here-document or a for loop kept whole with the line that opens it, comments and blank lines dropped."""
    lines, result, k = text.splitlines(), [], 0
    while k < len(lines):
        line, k = lines[k], k + 1
        here = re.search(r"<<-?'?(\w+)'?", line)
        if here or re.match(r"\s*for ", line):
            closing = here.group(1) if here else "done"
            while k < len(lines):
                line, k = line + "\n" + lines[k], k + 1
                if lines[k - 1].strip() == closing:
                    break
        else:
            while line.endswith("\\") or _scan(line)[0]:
                line = line[:-1].rstrip() + " " + lines[k].strip() if line.endswith("\\") else line + "\n" + lines[k]
                k += 1
            line = line[:_scan(line)[1]]
        if line.strip():
            result.append(line.strip())
    return result


def is_fast(command: str) -> bool:
    return any(re.match(pattern, command) for pattern in FAST)


# --------------------------------------------------------------------------------- the programs' help

@cache
def help_text(program: tuple[str, ...]) -> str:
    """The --help of a program of the docs: ("continuum-arm", SUBCOMMAND), ("-m", MODULE) or a command line.

    The package's own programs print it in this process (the console script's entry point, or the
    module run as __main__), the others in a subprocess."""
    argv = sys.argv
    try:
        with contextlib.redirect_stdout(io.StringIO()) as out:
            if program[0] == "continuum-arm":
                (entry,) = metadata.entry_points(group="console_scripts", name="continuum-arm")
                sys.argv = [*program, "--help"]
                entry.load()()
            elif program[0] == "-m" and program[1].startswith("continuum_arm"):
                sys.argv = [program[1], "--help"]
                with warnings.catch_warnings():   # a module the package imported already runs again as __main__
                    warnings.simplefilter("ignore", RuntimeWarning)
                    runpy.run_module(program[1], run_name="__main__", alter_sys=True)
            else:
                run = subprocess.run([*program, "--help"], capture_output=True, text=True, timeout=60, cwd=REPO)
                assert run.returncode == 0, f"{' '.join(program)} --help failed: {run.stderr[-2000:]}"
                return run.stdout
    except SystemExit as done:
        assert done.code in (0, None), f"{' '.join(program)} --help exited {done.code}"
    finally:
        sys.argv = argv
    return out.getvalue()


@cache
def make_targets() -> set[str]:
    text = (REPO / "Makefile").read_text(encoding="utf-8")
    return set(re.findall(r"^([\w.-]+):", text, re.MULTILINE))


def program_of(words: list[str]) -> tuple[tuple[str, ...], list[str]]:
    """(the program, as help_text takes it, its arguments) of a command's words."""
    tool = words[0].removeprefix(".venv/bin/")
    if tool == "continuum-arm":
        return ("continuum-arm", words[1]), words[2:]
    if tool in ("python", "python3") and words[1] == "-m":
        return ("-m", words[2]) if words[2].startswith("continuum_arm") else (sys.executable, "-m", words[2]), words[3:]
    if tool in ("python", "python3") and words[1].endswith(".py"):
        assert (REPO / words[1]).is_file(), f"{words[1]}: no such script in the repository"
        return (sys.executable, str(REPO / words[1])), words[2:]
    raise AssertionError(f"{' '.join(words)}: a command of no program the docs test knows; add it to "
                         "tests/end_to_end/test_docs.py (FAST, or program_of)")


def check_command(command: str, page_text: str, written: set[str], workdir: Path = REPO) -> None:
    """A command not run: its program, options and input files exist (see the module docstring): files
    of the repository, of `workdir` (the FMUs in build/), or `written` by a command shown before."""
    words = shlex.split(command)
    if words[0] == "make":
        assert words[1] in make_targets(), f"{command}: no make target {words[1]}"
        return
    if words[0].endswith("pip") and words[1] == "install":
        pyproject = (REPO / "pyproject.toml").read_text(encoding="utf-8")
        for pin in words[2:]:
            assert f'"{pin}"' in pyproject, f"{command}: {pin} is not what pyproject.toml pins"
        return
    if words[0] == "for":       # the body's commands, the loop variable as its first value
        variable, first = words[1], words[3]
        body = command.split("; do", 1)[1].rsplit("done", 1)[0].replace(f'"${variable}"', first)
        for inner in commands(body):
            check_command(inner, page_text, written, workdir)
        return
    if words[0] == "cp":        # copies what the command before it wrote
        assert any(w.rstrip("/").startswith(tuple(written)) for w in words[1:-1]), f"{command}: copies nothing written"
        return
    program, args = program_of(words)
    usage = help_text(program)
    for k, arg in enumerate(args):
        option = OPTION.match(arg)
        if option:
            assert re.search(rf"(^|[\s,\[]){re.escape(option.group())}\b", usage), \
                f"{command}: {option.group()} is not an option of {' '.join(program)} (its --help)"
            if option.group() in OUTPUT_OPTIONS and k + 1 < len(args):
                written.add(args[k + 1])
            continue
        if k > 0 and args[k - 1] in OUTPUT_OPTIONS:
            continue
        if "://" in arg or not ("/" in arg or re.search(r"\.(csv|json|fmu|xml|png)$", arg)):
            continue
        known = (arg in written or (REPO / arg).exists() or (workdir / arg).exists() or any(REPO.glob(arg))
                 or any(arg.startswith(w.rstrip("/") + "/") for w in written))
        if not known:
            assert arg in USER_FILES, f"{command}: reads {arg}, which nothing shown before it makes"
            assert USER_FILES[arg] in page_text, f"{command}: the page does not say how to make {arg}"


# ------------------------------------------------------------------------------------------ the runs

@pytest.fixture(scope="module")
def doc_fmus(build_arm_fmu, payload_fmus) -> dict[str, Path]:
    """The FMUs the pages' examples read, by the path they use."""
    return {"ContinuumArm.fmu": build_arm_fmu("pythonfmu"), "Payload.fmu": payload_fmus["pythonfmu"]}


def workdir_for(tmp_path: Path, fmus: dict[str, Path]) -> Path:
    """A folder laid out as the repository root the pages run from: build/ with the FMUs, .venv."""
    (tmp_path / "build").mkdir()
    for name, fmu in fmus.items():
        (tmp_path / "build" / name).symlink_to(fmu)
    (tmp_path / ".venv").symlink_to(sys.prefix)
    for tracked in ("scenarios", "data"):
        (tmp_path / tracked).symlink_to(REPO / tracked)
    return tmp_path


def needs_ecos(block: Block) -> bool:
    return "ecos" in block.text.lower()


def run_block(block: Block, workdir: Path) -> None:
    argv = [sys.executable, "-c", block.text] if block.lang == "python" else ["bash", "-euo", "pipefail", "-c", block.text]
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    env["MPLBACKEND"] = "Agg"
    run = subprocess.run(argv, cwd=workdir, capture_output=True, text=True, timeout=BLOCK_TIMEOUT, env=env)
    assert run.returncode == 0, f"{block} failed (exit {run.returncode}):\n{run.stdout[-2000:]}\n{run.stderr[-4000:]}"


PAGES_WITH_CODE = [p for p in PAGES if any(b.lang in ("python", "sh", "bash") for b in blocks(p))]


@pytest.mark.parametrize("page", PAGES_WITH_CODE, ids=lambda p: str(p.relative_to(REPO)))
def test_the_examples_of_a_page_run_and_its_commands_name_what_they_need(page, doc_fmus, tmp_path):
    from requirements_of_hosts import ECOS_MISSING

    workdir, text, written, skipped = workdir_for(tmp_path, doc_fmus), page.read_text(encoding="utf-8"), set(), []
    for block in blocks(page):
        if block.lang not in ("python", "sh", "bash"):
            continue
        fast = block.lang == "python" or all(is_fast(c) for c in commands(block.text))
        if fast and ECOS_MISSING and (needs_ecos(block) or (skipped and block.lang != "python")):
            skipped.append(f"{block}: {ECOS_MISSING}")   # a shell block after it may read what it wrote
            continue
        if fast:
            run_block(block, workdir)
        else:
            for command in commands(block.text):
                check_command(command, text, written, workdir)
    if skipped:
        pytest.skip("; ".join(skipped))


def test_a_command_that_reads_a_file_nothing_makes_is_caught():
    page = "Nothing here says how to make it."
    with pytest.raises(AssertionError, match="lab/other.csv, which nothing shown before it makes"):
        check_command(".venv/bin/continuum-arm identify lab/other.csv --fit Kmin -o out.json", page, set())
    with pytest.raises(AssertionError, match="does not say how to make lab/step_p\\*.csv"):
        check_command(".venv/bin/continuum-arm identify lab/step_p*.csv --fit Kmin -o out.json", page, set())
    with pytest.raises(AssertionError, match="my_arm.json, which nothing shown before it makes"):
        check_command(".venv/bin/continuum-arm build --params my_arm.json", page, set())
    with pytest.raises(AssertionError, match="--no-such-option is not an option of continuum-arm build"):
        check_command(".venv/bin/continuum-arm build --no-such-option", page, set())
    with pytest.raises(AssertionError, match="no make target nonesuch"):
        check_command("make nonesuch", page, set())
    check_command(".venv/bin/continuum-arm build --params lab/FITTED.json", page, {"lab/FITTED.json"})


def test_commands_of_a_block_are_split_as_a_shell_reads_them():
    text = ("make demo    # a comment\n\n.venv/bin/continuum-arm build \\\n    -o build/X.fmu\n"
            "cat > build/a.xml <<'EOF'\n<a># not a comment</a>\nEOF\nfor n in a b; do\n    echo \"$n\"\ndone\n")
    assert commands(text) == ["make demo", ".venv/bin/continuum-arm build -o build/X.fmu",
                              "cat > build/a.xml <<'EOF'\n<a># not a comment</a>\nEOF",
                              'for n in a b; do\n    echo "$n"\ndone']


# ------------------------------------------------------------------------------------ the pages as text

def variables_table_region(text: str) -> tuple[int, int]:
    start, end = text.index(TABLE_BEGIN) + len(TABLE_BEGIN), text.index(TABLE_END)
    return start, end


def written_table() -> str:
    from continuum_arm.fmu.variables import markdown_table
    return "\n" + markdown_table(3)


def test_the_fmu_pages_variables_table_is_the_generated_one():
    text = (REPO / "docs" / "fmu.md").read_text(encoding="utf-8")
    start, end = variables_table_region(text)
    assert text[start:end] == written_table(), \
        "docs/fmu.md's variables table differs from markdown_table(3): python tests/end_to_end/test_docs.py --write-tables"


def test_the_readme_is_a_ten_minute_read():
    size = len((REPO / "README.md").read_bytes())
    assert size <= MAX_README_BYTES, f"README.md is {size} bytes, expected at most {MAX_README_BYTES}"


def test_the_readme_links_into_the_docs_and_every_link_resolves():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    links = re.findall(r"\]\(([^)#\s]+)", text)
    assert sum(link.startswith("docs/") and link.endswith(".md") for link in links) >= 8, links
    missing = [link for link in links if "://" not in link and not (REPO / link).exists()]
    assert not missing, f"README.md links to files that do not exist: {missing}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_no_page_cites_an_issue_number(page):
    cited = ISSUE.findall(page.read_text(encoding="utf-8"))
    assert not cited, f"{page.relative_to(REPO)} cites {cited}"


def test_the_site_builds_strictly(tmp_path):
    mkdocs = Path(sys.executable).parent / "mkdocs"
    if not mkdocs.exists():
        why = "mkdocs is not installed: pip install -e '.[docs]' (make docs does this; so does .ci/run)"
        pytest.fail(why) if os.environ.get("CI") else pytest.skip(why)
    run = subprocess.run([str(mkdocs), "build", "--strict", "--site-dir", str(tmp_path / "site")], cwd=REPO,
                         capture_output=True, text=True, timeout=300, env=dict(os.environ, NO_MKDOCS_2_WARNING="1"))
    assert run.returncode == 0, f"mkdocs build --strict failed:\n{run.stderr[-6000:]}"
    fmu_page = (tmp_path / "site" / "fmu.html").read_text(encoding="utf-8")
    assert "<code>section[3].lmax</code>" in fmu_page and "continuum_arm.model.arm.ContinuumArm" in \
        (tmp_path / "site" / "api" / "model.html").read_text(encoding="utf-8")
    for page in (tmp_path / "site").rglob("*.html"):   # the API pages too: the docstrings cite none either
        text = page.read_text(encoding="utf-8")
        cited = ISSUE.findall(text) + re.findall(r"\bDESIGN\.md", text)
        assert not cited, f"{page.relative_to(tmp_path / 'site')} cites {cited} (the design is docs/design.md)"


def write_tables() -> None:
    page = REPO / "docs" / "fmu.md"
    text = page.read_text(encoding="utf-8")
    start, end = variables_table_region(text)
    page.write_text(text[:start] + written_table() + text[end:], encoding="utf-8")
    print(f"wrote the variables table of {page}")


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="Rewrite what the docs hold generated.")
    parser.add_argument("--write-tables", action="store_true", required=True,
                        help="rewrite the variables table of docs/fmu.md from markdown_table(3)")
    parser.parse_args()
    write_tables()
