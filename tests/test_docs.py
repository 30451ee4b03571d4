"""The documentation cannot drift from the code.

* every shell command written in README.md and docs/**/*.md (in fenced ``bash``/``sh``/``console``
  blocks, indented code blocks and inline code: lines that start with ``.venv/bin/python``,
  ``python3``, ``mpirun``, ``.venv/bin/fem-poroib``/``fem-poroib`` or ``make``) names a script, a
  ``fem-poroib`` subcommand or a make target that exists, and every ``--flag`` it uses is one that
  script's ``--help`` lists (each ``--help`` run once);
* the commands of a fenced block marked by the line ``<!-- drift-test: run -->`` just above it, and
  every command with ``--quick``, run and succeed (under a timeout), from the repository's root;
* docs/scenes.md is the text ``fem-poroib scene-reference`` generates from the scene dataclasses.

The README's API and scene examples run in tests/test_readme.py.
"""

import functools
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import in_one_process

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
PAGES = [p for p in PAGES if not {"_build", "demos"} & set(p.relative_to(ROOT).parts[1:2])]
RUN_MARK = "<!-- drift-test: run -->"
SHELL_LANGUAGES = {"", "bash", "sh", "shell", "console", "shell-session"}
STARTS = re.compile(r"^(?:[A-Z_][A-Z0-9_]*=\S+\s+)*\[?(\.venv/bin/python3?|python3?|mpirun|\.venv/bin/fem-poroib|"
                    r"fem-poroib|make)(\s|$)")
PYTHONS = {".venv/bin/python", ".venv/bin/python3", "python", "python3"}
RUN_TIMEOUT = 900  # seconds, each command run
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


# --- finding the commands ----------------------------------------------------------------------

def _command_lines(lines):
    """Commands in the lines of a code block: prompt ``$ `` removed, continuation lines joined."""
    out = []
    for raw in lines:
        line = raw.strip()
        if line.startswith("$ "):
            line = line[2:]
        if out and (out[-1].endswith("\\") or (line and not STARTS.match(line) and out[-1].endswith("["))):
            out[-1] = out[-1].rstrip("\\").rstrip() + " " + line
        elif STARTS.match(line):
            out.append(line)
        elif out and line.startswith("[") and raw.startswith(" " * 6):  # an indented option list continued
            out[-1] += " " + line
    return out


def commands(path):
    """(page, line number, command, run?) for every command on a page."""
    found = []
    lines = path.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        fence = re.match(r"^(\s*)(```+|~~~+)\s*\{?([\w-]*)\}?", line)
        if fence:
            marker, language = fence.group(2), fence.group(3).lower()
            run = i > 0 and lines[i - 1].strip() == RUN_MARK
            body, start = [], i + 1
            i += 1
            while i < len(lines) and not lines[i].strip().startswith(marker):
                body.append(lines[i])
                i += 1
            if language in SHELL_LANGUAGES:
                found += [(path, start, c, run or "--quick" in c) for c in _command_lines(body)]
            i += 1
            continue
        if line.startswith("    ") and (i == 0 or not lines[i - 1].strip() or lines[i - 1].startswith("    ")):
            block, start = [], i + 1
            while i < len(lines) and (lines[i].startswith("    ") or not lines[i].strip()):
                block.append(lines[i])
                i += 1
            found += [(path, start, c, "--quick" in c) for c in _command_lines(block)]
            continue
        for span in re.findall(r"`([^`]+)`", line):
            span = span.strip()
            if STARTS.match(span):
                found.append((path, i + 1, span, False))
        i += 1
    return found


ALL = [c for page in PAGES for c in commands(page)]


def _tokens(command):
    text = re.sub(r"\[([^\[\]]*)\]", r" \1 ", command)  # [--flag VALUE] and [mpirun -n R]: their words
    text = text.replace("|", " ")
    try:
        return shlex.split(text, comments=True)
    except ValueError:
        return text.split("#", 1)[0].split()


def target(command):
    """What a command runs: ("script", path, flags), ("fem-poroib", subcommand, flags) or ("make", targets, [])."""
    words = _tokens(command)
    while words and re.match(r"^[A-Z_][A-Z0-9_]*=", words[0]):
        words.pop(0)
    if words and words[0] == "mpirun":
        words.pop(0)
        while words and words[0] not in PYTHONS and not words[0].endswith("fem-poroib"):
            words.pop(0)
    if not words:
        return None
    head, rest = words[0], words[1:]
    flags = lambda ws: sorted({w.split("=", 1)[0] for w in ws if re.match(r"^--[A-Za-z][\w-]*(=.*)?$", w)})  # noqa
    if head == "make":
        return ("make", [w for w in rest if not w.startswith("-") and "=" not in w], [])
    if head.endswith("fem-poroib"):
        sub = rest[0] if rest and not rest[0].startswith("-") else None
        return ("fem-poroib", sub, flags(rest))
    if head in PYTHONS:
        if rest[:2] == ["-m", "fem_poroib.cli"]:
            sub = rest[2] if len(rest) > 2 and not rest[2].startswith("-") else None
            return ("fem-poroib", sub, flags(rest[2:]))
        if rest and rest[0].endswith(".py"):
            return ("script", rest[0], flags(rest[1:]))
    return None


# --- what exists ---------------------------------------------------------------------------------

_BATCH_HELP = {}  # (kind, name) -> the --help text, from _batch_help's one process


def _batch_help(wanted):
    """Every script's and subcommand's --help in one process (:func:`helpers.in_one_process`); what fails
    there is left to help_flags, one process each."""
    wanted = sorted(wanted, key=str)
    calls = [(name, ["--help"]) if kind == "script" else ("fem-poroib", [*([name] if name else []), "--help"])
             for kind, name in wanted]
    for (kind, name), r in zip(wanted, in_one_process(calls)):
        if r.returncode == 0 and "--help" in r.stdout:
            _BATCH_HELP[kind, name] = r.stdout


@functools.lru_cache(maxsize=None)
def help_flags(kind, name):
    """The --flags that ``--help`` lists for a script or a fem-poroib subcommand (run once each)."""
    if (kind, name) in _BATCH_HELP:
        return frozenset(re.findall(r"(?<![\w-])--[A-Za-z][\w-]*", _BATCH_HELP[kind, name])) | {"--help"}
    if kind == "script":
        cmd = [sys.executable, str(ROOT / name), "--help"]
    else:
        cmd = [sys.executable, "-m", "fem_poroib.cli", *([name] if name else []), "--help"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT, env=ENV)
    assert r.returncode == 0, f"{' '.join(cmd)}: {r.stderr[-1000:]}"
    return frozenset(re.findall(r"(?<![\w-])--[A-Za-z][\w-]*", r.stdout)) | {"--help"}


def _help_or_none(kind, name):
    """help_flags, cached, or None where it fails (problems() then reports it, in order)."""
    try:
        return help_flags(kind, name)
    except AssertionError:
        return None


@functools.lru_cache(maxsize=None)
def make_targets():
    return frozenset(re.findall(r"^([A-Za-z][\w-]*)\s*:(?!=)", (ROOT / "Makefile").read_text(), flags=re.M))


def subcommands():
    r = subprocess.run([sys.executable, "-m", "fem_poroib.cli", "--help"], capture_output=True, text=True,
                       timeout=300, cwd=ROOT, env=ENV)
    return set(re.search(r"\{([\w,-]+)\}", r.stdout).group(1).split(","))


def problems(found):
    """One line for each command that names something missing or a flag its --help does not list."""
    lines, subs = [], None
    for path, number, command, _ in found:
        where = f"{os.path.relpath(path, ROOT)}:{number}: {command}"
        what = target(command)
        if what is None:
            continue  # e.g. python3 -c ..., a command on something else
        kind, name, flags = what
        if kind == "make":
            missing = [t for t in name if t not in make_targets()]
            if missing:
                lines.append(f"{where}: no make target {', '.join(missing)}")
            continue
        if kind == "script":
            if "/" not in name:
                continue  # the reader's own script (`python script.py`), not one of the repository's
            if not (ROOT / name).is_file():
                lines.append(f"{where}: no script {name}")
                continue
        else:
            subs = subs or subcommands()
            if name is not None and not re.match(r"^[a-z][\w-]*$", name):
                continue  # a placeholder (`fem-poroib …`, `fem-poroib COMMAND`)
            if name is not None and name not in subs:
                lines.append(f"{where}: no fem-poroib subcommand {name}")
                continue
        unknown = [f for f in flags if f not in help_flags(kind, name)]
        if unknown:
            lines.append(f"{where}: {', '.join(unknown)} not in its --help")
    return lines


# --- the tests -----------------------------------------------------------------------------------

def test_the_pages_hold_commands():
    assert any(p.name == "README.md" for p, *_ in ALL)
    assert all(target(c) is not None for *_, c, _ in ALL if c.startswith((".venv/bin/python demos/", "fem-poroib")))


def test_every_documented_flag_exists():
    from concurrent.futures import ThreadPoolExecutor

    wanted = set()  # each script's and subcommand's --help
    for _, _, command, _ in ALL:
        what = target(command)
        if what and what[0] == "script" and "/" in what[1] and (ROOT / what[1]).is_file():
            wanted.add((what[0], what[1]))
        elif what and what[0] not in ("make", "script") and (what[1] is None or re.match(r"^[a-z][\w-]*$", what[1])):
            wanted.add((what[0], what[1]))
    _batch_help(wanted)
    with ThreadPoolExecutor(2) as pool:  # what the batch could not read, one process each
        list(pool.map(lambda kn: _help_or_none(*kn), sorted(wanted, key=str)))
    broken = problems(ALL)
    assert not broken, "commands in the docs that the code does not have:\n" + "\n".join(broken)


def test_the_check_catches_a_flag_that_does_not_exist(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("Run\n\n```bash\n.venv/bin/python demos/torque.py --N 32 --no-such-flag 3\nmake nothing\n"
                    "```\n\nor `.venv/bin/fem-poroib run x.toml --output o --sample 1`\n\n"
                    "    .venv/bin/python demos/missing.py --N 3\n")
    found = commands(page)
    assert [c for *_, c, _ in found] == [".venv/bin/python demos/torque.py --N 32 --no-such-flag 3", "make nothing",
                                        ".venv/bin/fem-poroib run x.toml --output o --sample 1",
                                        ".venv/bin/python demos/missing.py --N 3"]
    page_rel = [(ROOT / "README.md", n, c, r) for _, n, c, r in found]  # reported as if on a page of the tree
    lines = problems(page_rel)
    assert len(lines) == 3, lines
    assert "--no-such-flag not in its --help" in lines[0] and "no make target nothing" in lines[1]
    assert "no script demos/missing.py" in lines[2]


def _runnable(command):
    text = " " + command + " "
    text = re.sub(r"(?<=\s)(\.venv/bin/python3?|python3?)(?=\s)", shlex.quote(sys.executable), text)
    text = re.sub(r"(?<=\s)(\.venv/bin/)?fem-poroib(?=\s)", f"{shlex.quote(sys.executable)} -m fem_poroib.cli", text)
    return text.strip()


RUN = [(p, n, c) for p, n, c, run in ALL if run]


@pytest.mark.parametrize("page, number, command", RUN,
                         ids=[f"{p.relative_to(ROOT)}:{n}" for p, n, _ in RUN] or None)
def test_marked_and_quick_commands_run(page, number, command):
    r = subprocess.run(["bash", "-c", _runnable(command)], capture_output=True, text=True, timeout=RUN_TIMEOUT,
                       cwd=ROOT, env=ENV)
    assert r.returncode == 0, f"{page.relative_to(ROOT)}:{number}: {command}\n{r.stderr[-2000:]}"


def test_scene_reference_is_current():
    from fem_poroib.cli import SCENE_REFERENCE, scene_reference

    committed = (ROOT / SCENE_REFERENCE).read_text(encoding="utf-8")
    assert committed == scene_reference(), ("docs/scenes.md differs from the scene dataclasses: run "
                                            ".venv/bin/fem-poroib scene-reference --output docs/scenes.md")


def test_scene_reference_lists_every_key():
    from dataclasses import fields

    from fem_poroib import scene as sc

    text = (ROOT / "docs" / "scenes.md").read_text(encoding="utf-8")
    for cls in (sc.Scene, sc.FluidSpec, sc.CurveSpec, sc.NetworkSpec, sc.LinkSpec, sc.AdhesionSpec, sc.TimeSpec):
        for f in fields(cls):
            if f.name != "name" or cls is sc.Scene:
                assert f"| `{f.name}` |" in text, (cls.__name__, f.name)
                assert f.metadata.get("doc"), f"{cls.__name__}.{f.name} has no description"
    assert "| `shear_speed` |" in text and "µm/s" in text


def test_every_figure_a_page_shows_is_drawn_by_make_figures():
    """The pictures the pages show (docs/figures/*.png) are the ones docs/make_figures.py draws: none shown that
    it does not draw, none drawn that no page shows, and each of them in docs/figures."""
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        from make_figures import PLAN
    finally:
        sys.path.pop(0)
    shown = set()
    for page in PAGES:
        shown |= set(re.findall(r"!\[[^\]]*\]\((?:\.\./)*(?:docs/)?figures/([\w.-]+\.png)\)", page.read_text()))
    assert shown == set(PLAN), (f"shown, not drawn: {sorted(shown - set(PLAN))}; "
                                f"drawn, not shown: {sorted(set(PLAN) - shown)}")
    assert all((ROOT / "docs" / "figures" / name).is_file() for name in PLAN)
