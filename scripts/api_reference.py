"""Write ``docs/api.md``, the reference of the public Python API, from the docstrings.

For each name in ``lt_graph.__all__`` (in that order): its signature and docstring; for a
class also its fields (dataclasses) or class attributes, and its public methods and properties
(those defined in lt-graph, with the special methods a user calls: ``len()``, ``[]``, ``with``),
each with signature and docstring; for ``INSTRUMENTS`` each model with its reading components
and alignment parameters.  Docstrings are taken with :func:`inspect.getdoc`, their reST roles
(``:func:`x```, double backquotes) turned into Markdown code.  The output depends only on the
code: no dates, no memory addresses, members in definition order.

    .venv/bin/python scripts/api_reference.py            # rewrite docs/api.md
    .venv/bin/python scripts/api_reference.py --check    # exit 1 if docs/api.md is not up to date

``tests/test_api_reference.py`` holds the committed page equal to :func:`render`.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import importlib
import inspect
import io
import re
import sys
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import lt_graph  # noqa: E402

OUTPUT = ROOT / "docs" / "api.md"
PREFIX = "lt"  # as in ``import lt_graph as lt``
SPECIAL_METHODS = ("__len__", "__getitem__", "__iter__", "__contains__", "__call__", "__enter__", "__exit__")
WRAP = 88  # signatures longer than this get one parameter per line
NO_DOCSTRING = "*No docstring.*"


class _Text(str):
    """An annotation or default shown as written (``inspect`` would quote a string annotation)."""

    def __repr__(self) -> str:
        return str(self)


# --------------------------------------------------------------------------- text


_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|attr|mod|data|exc|obj|const):`~?([^`]+)`")
_LITERAL = re.compile(r"``(.+?)``")


def _role(match: re.Match) -> str:
    target = match.group(1)
    if match.group(0).split("`")[1].startswith("~"):
        target = target.rsplit(".", 1)[-1]
    return f"`{target}`"


def markdown(doc: str | None) -> str:
    """A docstring (already dedented) as Markdown: reST roles and double backquotes to code spans, a
    paragraph ending in ``::`` introducing its indented block as a code block."""
    if not doc:
        return NO_DOCSTRING
    out = []
    for line in doc.splitlines():
        if line.startswith("    "):  # an indented (literal) block: as is
            out.append(line.rstrip())
            continue
        line = _ROLE.sub(_role, line)
        line = _LITERAL.sub(lambda m: f"`{m.group(1)}`", line)
        if line.endswith("::"):
            line = line[:-1]
        out.append(line.rstrip())
    return "\n".join(out).strip("\n")


def _annotation(annotation) -> str:
    if isinstance(annotation, str):  # as written (``from __future__ import annotations``), a forward reference unquoted
        return annotation[1:-1] if len(annotation) > 1 and annotation[0] == annotation[-1] in "'\"" else annotation
    if isinstance(annotation, type):
        return annotation.__qualname__ if annotation.__module__ == "builtins" else annotation.__name__
    return inspect.formatannotation(annotation)


def _default(value) -> str:
    text = repr(value)
    if " at 0x" in text:  # an object without a repr of its own: its type, not its address
        text = f"<{type(value).__name__}>"
    return text


def signature(obj, name: str, *, drop_first: bool = False) -> str:
    """``name(parameters) -> return`` with annotations as written, one parameter per line when long."""
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return f"{name}(...)"
    params = list(sig.parameters.values())
    if drop_first and params:
        params = params[1:]
    parts, star_done = [], False
    for i, p in enumerate(params):
        if p.kind is p.KEYWORD_ONLY and not star_done:
            parts.append("*")
            star_done = True
        if p.kind is p.VAR_POSITIONAL:
            star_done = True
        shown = p.replace(annotation=_Text(_annotation(p.annotation)) if p.annotation is not p.empty else p.empty,
                          default=_Text(_default(p.default)) if p.default is not p.empty else p.empty)
        parts.append(str(shown))
        if p.kind is p.POSITIONAL_ONLY and (i + 1 == len(params) or params[i + 1].kind is not p.POSITIONAL_ONLY):
            parts.append("/")
    returns = "" if sig.return_annotation is sig.empty else f" -> {_annotation(sig.return_annotation)}"
    one_line = f"{name}({', '.join(parts)}){returns}"
    if len(one_line) <= WRAP or not parts:
        return one_line
    return f"{name}(\n" + "".join(f"    {part},\n" for part in parts) + f"){returns}"


def _quote(text: str) -> str:
    """``text`` as a Markdown block quote."""
    return "\n".join(f"> {line}" if line else ">" for line in text.splitlines())


def code(text: str) -> str:
    return f"```python\n{text}\n```"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


# --------------------------------------------------------------------------- source comments


def _comments(cls: type) -> dict[str, str]:
    """Per annotated class attribute: its trailing ``# comment`` or the ``#:`` lines above it."""
    try:
        lines, start = inspect.getsourcelines(cls)
    except (OSError, TypeError):
        return {}
    source = "".join(lines)
    trailing: dict[int, str] = {}
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            trailing[token.start[0]] = token.string
    tree = ast.parse(inspect.cleandoc("\n" + source) if source[:1].isspace() else source)
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    out = {}
    for node in body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        line = node.lineno
        comment = trailing.get(line, "")
        if comment and not lines[line - 1].lstrip().startswith("#"):
            out[node.target.id] = comment.lstrip("#").strip()
            continue
        above, k = [], line - 1
        while k >= 1 and lines[k - 1].lstrip().startswith("#:"):
            above.insert(0, lines[k - 1].lstrip()[2:].strip())
            k -= 1
        if above:
            out[node.target.id] = " ".join(above)
    return out


def _attribute_docstrings(module_name: str) -> dict[str, str]:
    """Module-level ``NAME = ...`` followed by a string literal: that string, by NAME."""
    module = importlib.import_module(module_name)
    try:
        tree = ast.parse(inspect.getsource(module))
    except (OSError, TypeError):
        return {}
    out = {}
    for first, second in zip(tree.body, tree.body[1:]):
        targets = first.targets if isinstance(first, ast.Assign) else [first.target] if isinstance(first, ast.AnnAssign) else []
        if isinstance(second, ast.Expr) and isinstance(second.value, ast.Constant) and isinstance(second.value.value, str):
            for target in targets:
                if isinstance(target, ast.Name):
                    out[target.id] = inspect.cleandoc(second.value.value)
    return out


def _value_docstring(name: str, value) -> str | None:
    """The string literal after ``NAME = ...`` in the lt-graph module that holds ``value`` as ``NAME`` (the
    first such module by name; ``lt_graph`` itself last), or None."""
    modules = sorted(m for m in sys.modules if m.startswith("lt_graph.")) + ["lt_graph"]
    for module_name in modules:
        module = sys.modules.get(module_name)
        if module is not None and vars(module).get(name) is value:
            doc = _attribute_docstrings(module_name).get(name)
            if doc:
                return doc
    return None


# --------------------------------------------------------------------------- sections


def _members(cls: type) -> list[tuple[str, object, type]]:
    """Public methods and properties (and the special methods a user calls) defined in lt-graph, in
    definition order: the class's own first, then those it inherits from lt-graph bases."""
    fields = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set()
    seen, out = set(), []
    for owner in cls.__mro__:
        if not owner.__module__.startswith("lt_graph"):
            continue
        for name, raw in vars(owner).items():
            if name in seen or name in fields or (name.startswith("_") and name not in SPECIAL_METHODS):
                continue
            if isinstance(raw, (property, staticmethod, classmethod)) or inspect.isfunction(raw):
                seen.add(name)
                out.append((name, raw, owner))
    return out


def _member_section(cls_name: str, cls: type, name: str, raw, owner: type) -> list[str]:
    qualified = f"{PREFIX}.{cls_name}.{name}"
    inherited = f" (from `{owner.__name__}`)" if owner is not cls else ""
    if isinstance(raw, property):
        returns = ""
        if raw.fget is not None:
            annotation = inspect.signature(raw.fget).return_annotation
            returns = "" if annotation is inspect.Signature.empty else f" -> {_annotation(annotation)}"
        head, text = f"{name}{returns}", inspect.getdoc(raw)
        kind = "property"
    else:
        function = raw.__func__ if isinstance(raw, (staticmethod, classmethod)) else raw
        head = signature(function, name, drop_first=not isinstance(raw, staticmethod))
        text = inspect.getdoc(getattr(cls, name))
        kind = "classmethod" if isinstance(raw, classmethod) else "staticmethod" if isinstance(raw, staticmethod) \
            else "method"
    return [f"#### `{qualified}`", "", f"*{kind}*{inherited}", "", code(head), "", markdown(text), ""]


def _fields_table(cls: type) -> list[str]:
    comments = _comments(cls)
    rows = ["| field | type | default | note |", "|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = f"`{_default(f.default)}`"
        elif f.default_factory is not dataclasses.MISSING:
            default = f"`{getattr(f.default_factory, '__name__', 'factory')}()`"
        else:
            default = "required"
        rows.append(f"| `{f.name}` | `{_cell(_annotation(f.type))}` | {_cell(default)} | "
                    f"{_cell(markdown(comments.get(f.name, '')) if f.name in comments else '')} |")
    return ["Fields:", ""] + rows + [""]


def _class_attributes_table(cls: type) -> list[str]:
    comments = _comments(cls)
    annotations = {}
    for owner in reversed(cls.__mro__):
        if owner.__module__.startswith("lt_graph"):
            annotations.update(vars(owner).get("__annotations__", {}))
    public = [name for name in annotations if not name.startswith("_")]
    if not public:
        return []
    rows = ["| attribute | type | value | note |", "|---|---|---|---|"]
    for name in public:
        value = f"`{_default(getattr(cls, name))}`" if hasattr(cls, name) else "set by each model"
        if len(value) > 60:
            value = f"`{type(getattr(cls, name)).__name__}` of {len(getattr(cls, name))}" \
                if hasattr(getattr(cls, name), "__len__") else "(long)"
        note = markdown(comments[name]) if name in comments else ""
        rows.append(f"| `{name}` | `{_cell(_annotation(annotations[name]))}` | {_cell(value)} | {_cell(note)} |")
    return ["Class attributes:", ""] + rows + [""]


def _class_section(name: str, cls: type) -> list[str]:
    lines = [code(signature(cls, f"{PREFIX}.{name}")), ""]
    doc = cls.__doc__
    generated = dataclasses.is_dataclass(cls) and doc is not None and doc.startswith(f"{cls.__name__}(")
    lines += [markdown(None if generated else inspect.getdoc(cls)), ""]
    if "(module docstring)" in (doc or ""):  # the class defers to its module's docstring: give it here
        module = sys.modules[cls.__module__]
        lines += [f"From the docstring of `{cls.__module__}`:", "", _quote(markdown(inspect.getdoc(module))), ""]
    if dataclasses.is_dataclass(cls):
        lines += _fields_table(cls)
    else:
        lines += _class_attributes_table(cls)
    if issubclass(cls, BaseException):
        lines += [f"A subclass of `{cls.__mro__[1].__name__}`.", ""]
    for member, raw, owner in _members(cls):
        lines += _member_section(name, cls, member, raw, owner)
    return lines


def _value_type(mapping: dict) -> str:
    """The most specific lt-graph class every value of ``mapping`` is an instance of (else ``object``)."""
    values = list(mapping.values())
    for cls in type(values[0]).__mro__ if values else ():
        if cls.__module__.startswith("lt_graph") and all(isinstance(v, cls) for v in values):
            return cls.__name__
    return "object"


def _instruments_section(name: str, value: dict) -> list[str]:
    lines = [code(f"{PREFIX}.{name}: dict[str, {_value_type(value)}]"), "", markdown(_value_docstring(name, value)), ""]
    for key, model in value.items():
        cls = type(model)
        summary = markdown((inspect.getdoc(cls) or "").split("\n\n")[0] or None)
        lines += [f"### `{PREFIX}.{name}[{key!r}]`", "", f"`{cls.__name__}`: {summary}", "",
                  f"Reading components: {', '.join(f'`{c}`' for c in model.components)}.", ""]
        if model.parameters:
            lines += [f"Alignment parameters (`[trackers.alignment]`, kind `{model.parameter_kind}`):", "",
                      "| name | meaning |", "|---|---|"]
            lines += [f"| `{p.name}` | {_cell(p.meaning)} |" for p in model.parameters]
            lines.append("")
        else:
            lines += ["No alignment parameters.", ""]
    return lines


def _value_section(name: str, value) -> list[str]:
    doc = _value_docstring(name, value)
    return [code(f"{PREFIX}.{name} = {_default(value)}"), ""] + ([markdown(doc), ""] if doc else [])


def render() -> str:
    """The whole page, as written to ``docs/api.md``."""
    names = list(lt_graph.__all__)
    lines = ["# lt-graph Python API reference", "",
             "<!-- Generated from the docstrings by scripts/api_reference.py; do not edit by hand. "
             "Run `python scripts/api_reference.py` after changing lt_graph.__all__ or a docstring. -->", "",
             markdown(inspect.getdoc(lt_graph)), "", "## Contents", ""]
    lines += [f"- [`{PREFIX}.{name}`](#{_anchor(name)})" for name in names]
    lines.append("")
    for name in names:
        value = getattr(lt_graph, name)
        lines += [f"## `{PREFIX}.{name}`", ""]
        if inspect.isclass(value):
            lines += _class_section(name, value)
        elif inspect.isfunction(value):
            lines += [code(signature(value, f"{PREFIX}.{name}")), "", markdown(inspect.getdoc(value)), ""]
        elif name == "INSTRUMENTS":
            lines += _instruments_section(name, value)
        else:
            lines += _value_section(name, value)
    text = "\n".join(lines)
    text = re.sub(r"\n{3,}", "\n\n", text).rstrip("\n") + "\n"
    return text


def _anchor(name: str) -> str:
    """GitHub's heading anchor of ``## `lt.NAME` ``: lower case, punctuation but - and _ dropped."""
    return re.sub(r"[^a-z0-9_\- ]", "", f"{PREFIX}.{name}".lower()).replace(" ", "-")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=OUTPUT, help="output file (default: docs/api.md)")
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 if the file is not up to date")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
        if current != text:
            print(f"{args.out} is not up to date: run python scripts/api_reference.py", file=sys.stderr)
            return 1
        print(f"{args.out} is up to date")
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out} ({len(lt_graph.__all__)} names)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
