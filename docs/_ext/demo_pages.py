"""The demos as documentation pages, made from their own source when the build starts.

Every ``demos/*.py`` is a jupytext-style "light" script: comment blocks at the top level (``# ``
lines) are its text, in Markdown, and the rest its code; ``# +`` and ``# -`` lines mark cells of code
that hold comments of their own.  :func:`to_markdown` turns one into a Markdown page (text as it is
written, code in ``python`` blocks), and the extension writes one page per demo into
``docs/demos/`` (generated, not committed) with an index, before Sphinx reads the sources.
"""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEMOS = ROOT / "demos"
OUT = "demos"  # under the docs folder

_MARKER = re.compile(r"^# [+-]\s*$|^# %%")


def _is_text(line):
    return line == "#" or line.startswith("# ")


def to_markdown(source, name):
    """Markdown of a light-format script: its comment blocks as text, its code as ``python`` blocks."""
    lines = source.splitlines()
    if lines and lines[0].startswith("#!"):
        lines = lines[1:]
    out, code, in_cell = [], [], False

    def flush():
        while code and not code[0].strip():
            code.pop(0)
        while code and not code[-1].strip():
            code.pop()
        if code:
            out.extend(["", "```python", *code, "```", ""])
        code.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        if _MARKER.match(line):
            flush()
            in_cell = line.startswith("# +") or line.startswith("# %%")
            i += 1
            continue
        # a comment block at the top level, outside a marked cell, standing alone: text
        if not in_cell and _is_text(line) and (not code or not code[-1].strip()):
            block = []
            while i < len(lines) and _is_text(lines[i]):
                block.append(lines[i][2:] if lines[i].startswith("# ") else "")
                i += 1
            if i < len(lines) and lines[i].strip() and not _MARKER.match(lines[i]):
                code.extend("# " + b if b else "#" for b in block)  # a comment on the code below it
                continue
            flush()
            out.extend(["", *block, ""])
            continue
        code.append(line)
        i += 1
    flush()
    text = "\n".join(out).strip() + "\n"
    text = re.sub(r"\n{3,}", "\n\n", text)
    source_note = f"\n*This page is the script `demos/{name}` itself: its comments as text, its code as written.*\n"
    first, _, rest = text.partition("\n")
    if not first.startswith("# "):
        first, rest = f"# demos/{name}", text
    return first + "\n" + source_note + rest


def write_pages(docs):
    """Write ``docs/demos/<demo>.md`` for every demo and ``docs/demos/index.md``; the page names."""
    folder = Path(docs) / OUT
    folder.mkdir(exist_ok=True)
    names = []
    for script in sorted(DEMOS.glob("*.py")):
        page = folder / f"{script.stem}.md"
        text = to_markdown(script.read_text(encoding="utf-8"), script.name)
        if not page.exists() or page.read_text(encoding="utf-8") != text:
            page.write_text(text, encoding="utf-8")
        names.append(script.stem)
    for stale in folder.glob("*.md"):
        if stale.stem not in names and stale.stem != "index":
            stale.unlink()
    index = ["# The demos", "", "Each demo is a script in `demos/` written to be read: these pages are the scripts "
             "themselves. Run one with `.venv/bin/python demos/NAME.py --help` to see its options.", "",
             "```{toctree}", ":maxdepth: 1", "", *names, "```", ""]
    text = "\n".join(index)
    path = folder / "index.md"
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")
    return names


def _builder_inited(app):
    write_pages(app.srcdir)


def setup(app):
    app.connect("builder-inited", _builder_inited)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
