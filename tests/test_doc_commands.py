"""Every command the docs show, composed (issue 32): each ``python -m dvlprob ...``, ``dvlprob ...``
and ``make ...`` line of README.md and docs/*.md, in a code block or an inline code span, is taken
apart and checked without reading data: a job's overrides composed with Hydra (its hydra config
too, so that a launcher's keys are checked) and through every group's check and the estimator's
constructor, each job of a sweep (its own comma lists and its experiment's sweeper params
expanded); a subcommand's overrides the same way and its own options by its own parser; a make
target against the Makefile. A renamed key or group fails here."""

from __future__ import annotations

import re
import shlex

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tests.conftest import ROOT

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
CALLS = (".venv/bin/python -m dvlprob", "python -m dvlprob", "dvlprob")
#: A command line: one of the calls (then a space or the end), or make.
COMMAND = re.compile(r"^(?:(?:\.venv/bin/python -m dvlprob|python -m dvlprob|dvlprob)(?: |$)|make )")
#: A subcommand's own options: flags, and options that take a value.
OWN = {"calibrate": (("--fix-time-offsets",), ("--json",)), "check-data": (("--warn-only",), ("--json",)), "labels": ((), ("--json",)),
       "export-log": ((), ("--out",)), "replay": ((), ("--speed", "--out", "--bag"))}


def shown_commands() -> list[tuple[str, str]]:
    """(where, command) for each command line of the docs: code blocks' lines (joined across
    backslash continuations, comments dropped) and inline code spans, split at ``&&``."""
    found = []
    for doc in DOCS:
        text = doc.read_text()
        lines = []
        for block in re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.S):
            lines += re.sub(r"\\\n\s*", " ", block).splitlines()
        prose = re.sub(r"```.*?```", "", text, flags=re.S)
        lines += re.findall(r"`([^`\n]+)`", prose)
        for line in lines:
            line = re.sub(r"\s+#\s.*$", "", line.strip().removeprefix("$ "))
            for part in line.split("&&"):
                part = part.strip()
                # a user's own conf folder (hydra.searchpath) is not this tree's to compose
                if COMMAND.match(part) and "..." not in part and part not in CALLS and "hydra.searchpath" not in part:
                    found.append((f"{doc.relative_to(ROOT)}", part))
    return found


def placeholders(command: str) -> str:
    """A doc's placeholders filled: ``<a|b|c>`` (one of) as the sweep ``a,b,c``, ``<name>`` as ``name``;
    a trailing ``&`` (run in the background) dropped."""
    command = re.sub(r"<([^<>]*\|[^<>]*)>", lambda m: m.group(1).replace("|", ","), command)
    return re.sub(r"<([^<>|]+)>", r"\1", command).removesuffix("&").strip()


def split_call(command: str) -> list[str]:
    for call in CALLS:
        if command.startswith(call + " ") or command == call:
            return shlex.split(command[len(call):])
    raise AssertionError(command)


def split_top(value: str) -> list[str]:
    """A sweep's values: ``value`` split at the commas outside brackets and quotes."""
    parts, depth, quote, current = [], 0, "", ""
    for ch in value:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(current)
            current = ""
            continue
        current += ch
    return parts + [current]


def sweep(overrides: list[str], hydra_params: dict[str, str]) -> list[list[str]]:
    """The jobs that put every value of a sweep through composition: the comma lists of the command
    line (outside brackets) and of the experiment's ``hydra.sweeper.params`` (unless the command
    line sets the key), each value of each swept key once with the others at their first value
    (a renamed key or option fails in one of them; the full product is the sweep's own)."""
    axes = []
    for o in overrides:
        key, eq, value = o.partition("=")
        axes.append([f"{key}={v}" for v in split_top(value)] if eq and not key.startswith("hydra.") else [o])
    given = {o.split("=")[0].lstrip("+~") for o in overrides}
    axes += [[f"{k}={v}" for v in split_top(str(values))] for k, values in hydra_params.items() if k.lstrip("+") not in given]
    first = [axis[0] for axis in axes]
    return [first] + [first[:i] + [v] + first[i + 1:] for i, axis in enumerate(axes) for v in axis[1:]]


#: Jobs already checked (many docs show the same command), and Hydra's composition of each set of
#: group choices (0.3 s each): a job's plain values are merged onto it with the schema's types;
#: with Hydra's own config (``HYDRA_COMPOSED``, once per set of choices) for a command's sweeper
#: params and its hydra keys.
CHECKED: set[tuple[tuple[str, ...], bool]] = set()
COMPOSED: dict[tuple[str, ...], object] = {}
HYDRA_COMPOSED: dict[tuple[str, ...], object] = {}
GROUPS = {p.relative_to(ROOT / "conf").as_posix() for p in (ROOT / "conf").rglob("*") if p.is_dir()}


def is_choice(override: str) -> bool:
    """Whether an override chooses a config group's option (or sets Hydra's own config)."""
    key = override.split("=")[0].lstrip("+~")
    return key in GROUPS or "/" in key or key.startswith("hydra")


def job_config(job: list[str], hydra_config: bool = False):
    """A job's config: its group choices composed by Hydra (once per set), its values merged;
    with Hydra's own config under ``hydra`` if asked."""
    choices = tuple(o for o in job if is_choice(o))
    cache = HYDRA_COMPOSED if hydra_config else COMPOSED
    if choices not in cache:
        cache[choices] = compose(config_name="config", overrides=list(choices), return_hydra_config=hydra_config)
    node = cache[choices].copy()
    values = [o.lstrip("+") for o in job if not is_choice(o)]
    if values:
        node.merge_with(OmegaConf.from_dotlist(values))
    return node


def check_job(overrides: list[str], test_set: bool = True) -> int:
    """Compose a job's overrides (hydra config too), then each job of its sweep through the
    config's checks (``data.test`` only with ``test_set``: calibrate does not use it) and the
    estimator's constructor; the number of jobs."""
    from dvlprob import config
    from dvlprob.config.registry import CONF_DIR, register
    from dvlprob.build import build_estimator

    register()
    overrides = [o for o in overrides if o not in ("-m", "--multirun")]
    if "--cfg" in overrides:
        i = overrides.index("--cfg")
        overrides = overrides[:i] + overrides[i + 2:]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        first = job_config(sweep(overrides, {})[0], hydra_config=True)
        params = first.hydra.sweeper.get("params")
        jobs = sweep(overrides, OmegaConf.to_container(params) if params else {})
        for job in jobs:
            if (tuple(job), test_set) in CHECKED:
                continue
            cfg = config.load(job_config(job))
            if not test_set:
                cfg.data.test = []
            config.check(cfg, test_set)
            build_estimator(cfg)
            CHECKED.add((tuple(job), test_set))
    return len(jobs)


def check_command(command: str) -> None:
    command = placeholders(command)
    if command.startswith("make "):
        targets = set(re.findall(r"^([a-z][\w-]*):", (ROOT / "Makefile").read_text(), flags=re.M))
        words = [w for w in shlex.split(command)[1:] if "=" not in w]
        assert set(words) <= targets, f"make {words}: not a target of the Makefile ({sorted(targets)})"
        return
    args = split_call(command)
    if not args:
        return
    name, rest = args[0], args[1:]
    if name == "report":
        from dvlprob import report

        report.parser().parse_args(rest)
    elif name == "import-log":
        from dvlprob.data import importlog

        problems = importlog.parse(rest).problems
        assert not problems, problems
    elif name in OWN:
        from dvlprob.commands import options

        overrides, _ = options(rest, *OWN[name])
        check_job(overrides, test_set=name != "calibrate")
    else:
        check_job(args)


COMMANDS = shown_commands()


def test_the_docs_show_commands():
    where = {w for w, _ in COMMANDS}
    assert len(COMMANDS) > 40 and {"README.md", "docs/own_vehicle.md", "docs/tracking.md"} <= where


@pytest.mark.parametrize("where, command", COMMANDS, ids=[f"{w}:{c[:60]}" for w, c in COMMANDS])
def test_every_command_in_the_docs_composes(where, command):
    check_command(command)


def test_the_docs_call_the_tool_one_way():
    """One way to call the tool in every doc (the README says how): ``python -m dvlprob``."""
    odd = [(w, c) for w, c in COMMANDS if not c.startswith(("python -m dvlprob", "make "))]
    assert not odd
