"""The configuration reference (``docs/configuration.md``), generated from the structured configs
of ``dvlprob.config`` (each key's type, default and ``#:`` comment; the built-in estimators' from
``dvlprob.config.estimator.schemas``) and the conf groups under ``conf/`` (each option's header
comment), so that the page cannot drift from the code.

    python -m dvlprob.config_reference > docs/configuration.md
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import sys
from enum import Enum
from pathlib import Path

from dvlprob import config
from dvlprob.config.estimator import schema_tree
from dvlprob.config.registry import CONF_DIR

#: The schema of each conf group (``estimator`` has one per built-in, with the parts they share;
#: ``dropout`` sets ``dvl`` keys, ``dvl_error`` too, and ``experiment`` whole sweeps, so they have
#: none of their own).
GROUP_SCHEMAS: dict[str, list[type]] = {
    "data": [config.DataConfig, config.LabelsConfig, config.SimConfig, config.IMUErrorConfig],
    "dvl": [config.DVLConfig],
    "estimator": [*schema_tree(), config.TrainerConfig],
    "error_model": [config.ErrorModelConfig],
    "ekf": [config.EKFConfig],
    "tracking": [config.TrackingConfig],
}
#: Where a nested schema sits in the config tree.
PREFIX = {config.SimConfig: "data.sim.", config.IMUErrorConfig: "data.sim.imu_errors.",
          config.LabelsConfig: "data.labels.", config.TrainerConfig: "estimator.trainer."}


def field_comments(cls: type) -> tuple[dict[str, str], dict[str, str]]:
    """The ``#:`` comment lines directly above each field of a dataclass, joined (``{name: text}``),
    and the comments that fields on the consecutive lines below a commented one share with it."""
    lines = inspect.getsourcelines(cls)[0]
    own: dict[str, str] = {}
    shared: dict[str, str] = {}
    previous = None
    for node in ast.parse("".join(lines)).body[0].body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            above, k = [], node.lineno - 2
            while k >= 0 and lines[k].strip().startswith("#:"):
                above.insert(0, lines[k].strip()[2:].strip())
                k -= 1
            if above:
                own[node.target.id] = " ".join(above)
            elif previous is not None and previous.end_lineno == node.lineno - 1:
                text = own.get(previous.target.id) or shared.get(previous.target.id)
                if text:
                    shared[node.target.id] = text
            previous = node
    return own, shared


def key_comments(cls: type) -> dict[str, str]:
    """Each key's meaning in a schema and its bases: the comment directly above it in the most
    derived class that has one; else, for a key a subclass overrides without a comment, its base's;
    else the comment its run of consecutive fields shares."""
    own: dict[str, str] = {}
    shared: dict[str, str] = {}
    for c in reversed(cls.__mro__):  # the base first, the subclass last
        if dataclasses.is_dataclass(c):
            o, s = field_comments(c)
            own.update(o)
            shared.update({k: v for k, v in s.items() if k not in own})
    return {**shared, **own}


def cell(text: str) -> str:
    """Text in a Markdown table cell: its pipes escaped (``|v|`` stays ``|v|``)."""
    return text.replace("|", "\\|")


def default_of(f: dataclasses.Field) -> str:
    """A field's default as it reads in YAML; ``(required)`` for a missing one."""
    if f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    elif f.default is dataclasses.MISSING or f.default == "???":
        return "(required)"
    else:
        value = f.default
    if isinstance(value, Enum):
        value = value.value
    if isinstance(value, list):
        return "[" + ", ".join(map(str, value)) + "]"
    return "null" if value is None else str(value).replace("True", "true").replace("False", "false")


def annotation_of(cls: type, name: str) -> str:
    """A field's type as written in the source (``Optional[float]``, ``List[int]``)."""
    tree = ast.parse(inspect.getsource(cls))
    for node in tree.body[0].body:
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", None) == name:
            return ast.unparse(node.annotation)
    return "?"


def own_fields(cls: type) -> list[dataclasses.Field]:
    """The keys a schema defines or overrides (a subclass lists what its base does not), less
    its sections: fields that hold another schema, or a group (``estimator: Any``)."""
    base = next((b for b in cls.__mro__[1:] if dataclasses.is_dataclass(b)), None)
    inherited = {f.name: default_of(f) for f in dataclasses.fields(base)} if base else {}
    sections = {f.name for f in dataclasses.fields(cls) if f.type in ("Any", *config.__dict__)
                and (f.type == "Any" or dataclasses.is_dataclass(config.__dict__[f.type]))}
    return [f for f in dataclasses.fields(cls) if f.name not in sections
            and (f.name not in inherited or default_of(f) != inherited[f.name])]


def schema_table(cls: type, prefix: str) -> list[str]:
    """One schema as a Markdown table of key, type, default and meaning."""
    comments = key_comments(cls)
    base = next((b for b in cls.__mro__[1:] if dataclasses.is_dataclass(b)), None)
    doc = " ".join(inspect.getdoc(cls).split())
    rows = [f"`{cls.__name__}`" + (f" (the keys of `{base.__name__}` and these)" if base else "") + f": {doc}", "",
            "| key | type | default | meaning |", "| --- | --- | --- | --- |"]
    for f in own_fields(cls):
        owner = next(c for c in cls.__mro__ if f.name in getattr(c, "__annotations__", {}))
        rows.append(f"| `{prefix}{f.name}` | `{annotation_of(owner, f.name)}` | `{default_of(f)}` | "
                    f"{cell(comments.get(f.name, ''))} |")
    return rows + [""]


def yaml_header(path: Path) -> str:
    """The comment at the top of a conf file (its first paragraph), without ``@package`` lines."""
    text = []
    for line in path.read_text().splitlines():
        if not line.startswith("#"):
            break
        line = line.lstrip("#").strip()
        if line.startswith("@package"):
            continue
        if not line and text:
            break
        text.append(line)
    return cell(" ".join(text))


def group_options(group: str) -> list[str]:
    rows = ["| option | what it is |", "| --- | --- |"]
    for path in sorted((CONF_DIR / group).glob("*.yaml")):
        rows.append(f"| `{path.stem}` | {yaml_header(path)} |")
    return rows + [""]


def markdown() -> str:
    """The whole reference page."""
    out = ["# Configuration reference", "",
           "Generated by `python -m dvlprob.config_reference > docs/configuration.md` from the structured",
           "configs (`dvlprob/config/`) and `conf/`; `tests/test_docs.py` fails when it is out of date.",
           "Every key can be set on the command line (`python -m dvlprob dvl.bias=0.005`); a conf group",
           "is chosen with `group=option` (`estimator=mogpr_sensor`), an optional one with `+group=option`.",
           "An unknown key or a value of the wrong type is an error before any work starts.", "",
           "## Top level", "", *schema_table(config.Config, "")[2:]]
    for group in sorted(p.name for p in CONF_DIR.iterdir() if p.is_dir() and p.name != "hydra"):
        out += [f"## `{group}`", "", *group_options(group)]
        for cls in GROUP_SCHEMAS.get(group, []):
            out += schema_table(cls, PREFIX.get(cls, f"{group}."))
    return "\n".join(out).rstrip() + "\n"


def main() -> int:
    sys.stdout.write(markdown())
    return 0


if __name__ == "__main__":
    sys.exit(main())
