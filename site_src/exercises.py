"""One exercises page per lesson: the notebook's "Exercises" section, each exercise with its
self-check cell and its worked solution folded behind a "show solution" toggle.

The pieces come from where the course keeps them:

- the statements: the notebook's markdown from its ``## Exercises`` heading to the next heading of
  level 1 or 2 (``## Further reading``); each exercise is an item ``N. **Title.** text`` of the
  numbered list, anything else is the section's own prose;
- the checks: the code cells of that section, given to exercise ``N`` by their comment
  ``# exercise N: ...``;
- the worked solutions: the module the section names (``Solutions: `notebooks/solutions/lessonNN.py```),
  whose functions say in their docstring which exercise they solve (``Exercise N: ...``); the private
  helpers and constants a solution uses are shown with it;
- written answers, when the course has them: ``notebooks/solutions/<module stem>*.md``, split at
  headings that name an exercise (``## Exercise 4``); text under no such heading is shown at the top.
"""
from __future__ import annotations

import ast
import re
from dataclasses import dataclass, field
from pathlib import Path

HEADING = re.compile(r"^(#{1,2}) ")
EXERCISES = re.compile(r"^## Exercises\b")
ITEM = re.compile(r"^(\d+)\.\s+(.*)$")
TITLE = re.compile(r"^\*\*(.+?)\*\*\s*")
CHECK = re.compile(r"#\s*exercise\s+(\d+)\b", re.IGNORECASE)
SOLVES = re.compile(r"^Exercises?\s+([\d,\sand]+)", re.IGNORECASE)
MODULE = re.compile(r"^Solutions:\s*`([^`]+\.py)`\.?\s*$")
WRITTEN = re.compile(r"^#{1,6}\s+.*?\bExercise\s+(\d+)\b", re.IGNORECASE)
MD_HEADING = re.compile(r"^(#{1,6})\s+(.*)$")


@dataclass
class Exercise:
    """One exercise: ``number``, ``title`` (markdown), ``statement`` (markdown), ``checks`` (code of
    its check cells), ``solutions`` (Python source of the solution, helpers first) and ``written``
    (markdown answers)."""
    number: int
    title: str
    statement: str
    checks: list = field(default_factory=list)
    solutions: list = field(default_factory=list)
    written: list = field(default_factory=list)


def _source(cell) -> str:
    return cell["source"] if isinstance(cell["source"], str) else "".join(cell["source"])


def exercise_section(nb):
    """The "Exercises" section of a notebook (a dict or ``nbformat`` node).

    Returns:
        (prose, exercises, module): the section's markdown that is no exercise (a list of
        paragraphs, the "Solutions: ..." line left out), the :class:`Exercise` list in order (no
        solutions yet), and the solutions module the section names (a path relative to the
        repository, or None). ``([], [], None)`` when the notebook has no such section.

    Raises:
        ValueError: an exercise number that appears twice, or a check cell for an exercise that the
            section does not state.
    """
    lines, checks, inside = [], [], False
    for cell in nb["cells"]:
        text = _source(cell)
        if cell["cell_type"] == "markdown":
            rows = text.split("\n")
            if not inside:
                start = next((i for i, r in enumerate(rows) if EXERCISES.match(r)), None)
                if start is None:
                    continue
                inside, rows = True, rows[start + 1:]
            end = next((i for i, r in enumerate(rows) if HEADING.match(r)), None)
            lines += rows if end is None else rows[:end]
            lines.append("")
            if end is not None:
                break
        elif inside and cell["cell_type"] == "code":
            checks.append(text)
    if not inside:
        return [], [], None

    prose, exercises, module, block, current = [], [], None, [], None

    def close():
        if current is not None:
            body = "\n".join(block).strip()
            m = TITLE.match(body)
            title, statement = (m.group(1).rstrip("."), body[m.end():]) if m else (f"Exercise {current}", body)
            exercises.append(Exercise(current, title, _dedent(statement)))

    for row in lines:
        item = ITEM.match(row)
        if item:
            close()
            current, block = int(item.group(1)), [item.group(2)]
        elif current is not None and (row.startswith(" ") or not row.strip()):
            block.append(row)
        else:
            close()
            current, block = None, []
            m = MODULE.match(row.strip())
            if m:
                module = m.group(1)
            elif row.strip():
                prose.append(row)
    close()
    numbers = [e.number for e in exercises]
    if len(set(numbers)) != len(numbers):
        raise ValueError(f"exercise numbers repeat in the Exercises section: {numbers}")
    by_number = {e.number: e for e in exercises}
    for code in checks:
        m = CHECK.search(code)
        if m is None:
            prose.append(f"```python\n{code.strip()}\n```")
        elif int(m.group(1)) not in by_number:
            raise ValueError(f"a check cell names exercise {m.group(1)}, which the section does not state: {code[:80]!r}")
        else:
            by_number[int(m.group(1))].checks.append(code.strip())
    return prose, exercises, module


def _dedent(text: str) -> str:
    """The continuation lines of a list item without their list indentation."""
    rows = text.split("\n")
    indents = [len(r) - len(r.lstrip(" ")) for r in rows[1:] if r.strip()]
    cut = min(indents) if indents else 0
    return "\n".join([rows[0]] + [r[cut:] for r in rows[1:]]).strip()


def solutions(path: Path):
    """The worked solutions in the module at ``path``.

    Returns:
        (imports, by_exercise): the module's import statements (source) and, per exercise number,
        the source of the functions and classes that solve it (their docstring starts with
        ``Exercise N`` or ``Exercises N and M``), each preceded by the private helpers and
        module constants it uses.
    """
    text = path.read_text(encoding="utf-8")
    tree = ast.parse(text)
    imports = [ast.get_source_segment(text, n) for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))
               and not (isinstance(n, ast.ImportFrom) and n.module == "__future__")]
    named = {}
    for n in tree.body:
        if isinstance(n, (ast.FunctionDef, ast.ClassDef)):
            named[n.name] = n
        elif isinstance(n, (ast.Assign, ast.AnnAssign)):
            for t in (n.targets if isinstance(n, ast.Assign) else [n.target]):
                if isinstance(t, ast.Name):
                    named[t.id] = n
    by_exercise = {}
    for n in tree.body:
        if not isinstance(n, (ast.FunctionDef, ast.ClassDef)):
            continue
        m = SOLVES.match(ast.get_docstring(n) or "")
        if not m:
            continue
        shown = []
        for dep in _uses(n, named):
            seg = ast.get_source_segment(text, named[dep], padded=False)
            if seg not in shown:
                shown.append(seg)
        shown.append(ast.get_source_segment(text, n))
        for k in map(int, re.findall(r"\d+", m.group(1))):
            by_exercise.setdefault(k, []).append("\n\n\n".join(shown))
    return imports, by_exercise


def _uses(node, named, seen=None):
    """Module-level names (private helpers, constants) that ``node`` uses, depth first, each
    once; public solution functions are not pulled in (they are shown with their own exercise)."""
    seen = set() if seen is None else seen
    out = []
    for n in ast.walk(node):
        if isinstance(n, ast.Name) and n.id in named and n.id not in seen and named[n.id] is not node:
            target = named[n.id]
            helper = n.id.startswith("_") or isinstance(target, (ast.Assign, ast.AnnAssign))
            if helper:
                seen.add(n.id)
                out += _uses(target, named, seen) + [n.id]
    return out


def written_answers(folder: Path, stem: str) -> dict:
    """Markdown answers in ``folder/<stem>*.md``: exercise number -> text, and None -> the text that
    is under no exercise heading (files in name order). The file's title (a level-1 heading) is
    left out and any other heading becomes a bold line: the answers go inside a ``<details>`` fold,
    where a heading would open a section of the page and break the fold."""
    out = {}
    end = object()
    for path in sorted(folder.glob(f"{stem}*.md")):
        key, rows = None, []
        for row in path.read_text(encoding="utf-8").split("\n") + [end]:
            m = None if row is end else WRITTEN.match(row)
            if m or row is end:
                text = "\n".join(rows).strip()
                if text:
                    out[key] = (out[key] + "\n\n" + text) if key in out else text
                key, rows = (int(m.group(1)) if m else None), []
            elif MD_HEADING.match(row):
                level, title = MD_HEADING.match(row).groups()
                if len(level) > 1:
                    rows.append(f"**{title.strip()}**")
            else:
                rows.append(row)
    return out


def lesson_label(stem: str) -> str:
    """``"lesson 06"`` for ``06_masked_interpolation``, ``"appendix A1"`` for ``A1_widgets_tour``."""
    head = stem.split("_")[0]
    return f"lesson {head}" if head.isdigit() else f"appendix {head}"


def _fold(parts: list) -> str:
    body = "\n\n".join(parts)
    return f'<details class="pandas-nb-solution">\n<summary>show solution</summary>\n\n{body}\n\n</details>'


def page(nb, stem: str, repo: Path, notebook_link: str) -> tuple:
    """The markdown of the exercises page of the notebook ``nb`` named ``stem``.

    Args:
        nb: the saved notebook (dict or ``nbformat`` node).
        stem: its file name without ``.ipynb``.
        repo: the repository root (the solutions module's path is relative to it).
        notebook_link: the link from the page to the lesson.

    Returns:
        (markdown, exercises): the page (None when the notebook has no Exercises section) and its
        :class:`Exercise` list, solutions filled in.

    Raises:
        ValueError: a solution for an exercise that the notebook does not state, or the errors of
            :func:`exercise_section`.
    """
    prose, exercises, module = exercise_section(nb)
    if not exercises:
        return None, []
    title = next((HEADING.sub("", r).strip() for c in nb["cells"] if c["cell_type"] == "markdown"
                  for r in _source(c).split("\n") if r.startswith("# ")), stem)
    imports, solved, written = [], {}, {}
    if module is not None:
        path = repo / module
        if not path.is_file():
            raise ValueError(f"{stem}: the Exercises section names {module}, which does not exist")
        imports, solved = solutions(path)
        written = written_answers(path.parent, path.stem)
    numbers = {e.number for e in exercises}
    stray = sorted((set(solved) | {k for k in written if k is not None}) - numbers)
    if stray:
        raise ValueError(f"{stem}: solutions for exercises {stray}, which the notebook does not state")
    for e in exercises:
        e.solutions = solved.get(e.number, [])
        e.written = [written[e.number]] if e.number in written else []
    label = lesson_label(stem)
    out = [f"# Exercises of {label}: {title}", "",
           f"The exercises of [{label}]({notebook_link}), each with the check cell that the notebook runs on "
           f"your answer and a worked solution" + (f" (from `{module}`)." if module else "."), ""]
    out += [p for p in prose] + ([""] if prose else [])
    if imports:
        out += ["The solutions use these imports:", "", "```python", *imports, "```", ""]
    if None in written:
        out += ["Written answers:", "", _fold([written[None]]), ""]
    for e in exercises:
        out += [f"## {e.number}. {e.title}", "", e.statement, ""]
        for code in e.checks:
            out += ["The notebook's check:", "", "```python", code, "```", ""]
        parts = [f"```python\n{s}\n```" for s in e.solutions] + e.written
        out += [_fold(parts) if parts else "*No worked solution in `notebooks/solutions/` yet.*", ""]
    return "\n".join(out), exercises
