"""The command lines and Python API calls the documentation shows still match the code.

Every ``seqrl ...`` line in a shell code block of README.md, docs/, DEVELOPMENT.md and
BENCHMARKS.md is parsed by the CLI's own parser (nothing runs): its subcommand and options exist,
and its ``section.key=value`` overrides are keys the command takes. A shipped config it names
loads with those overrides. Every ``seqrl.NAME`` a Python block calls is in the package.
"""

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

import seqrl
from seqrl.cli import _chosen_parser, _command_keys, build_parser
from seqrl.config import CONFIGS_DIR, load_config

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")), REPO / "DEVELOPMENT.md", REPO / "BENCHMARKS.md"]
SHELL = ("", "bash", "sh", "shell", "console")
PREFIXES = ("seqrl ", "python -m seqrl.cli ")


def code_blocks(text: str) -> list[tuple[str, int, str]]:
    """(language, line number, line) of every line inside a fenced code block, a line ending in
    ``\\`` joined with the next."""
    out, language, lines = [], None, text.splitlines()
    i = 0
    while i < len(lines):
        line, number = lines[i], i + 1
        fence = re.fullmatch(r"\s*```(\w*)\s*", line)
        if fence:
            language = fence.group(1) if language is None else None
        elif language is not None:
            while line.rstrip().endswith("\\") and i + 1 < len(lines):
                i += 1
                line = line.rstrip()[:-1] + " " + lines[i].strip()
            out.append((language, number, line))
        i += 1
    return out


def shell_commands(text: str) -> list[tuple[int, list[str]]]:
    """(line number, argv after ``seqrl``) of each seqrl command in the shell blocks of ``text``:
    commands chained with ``&&``, ``;`` or a pipe count one by one; usage synopses (``[--x]``) do not."""
    out = []
    for language, number, line in code_blocks(text):
        if language not in SHELL or re.search(r"\s\[", line):
            continue
        for part in re.split(r"\s(?:&&|\|\||;|\|)\s", line.strip().removeprefix("$ ")):
            prefix = next((p for p in PREFIXES if part.strip().startswith(p)), None)
            if prefix:
                out.append((number, shlex.split(part.strip().removeprefix(prefix), comments=True)))
    return out


def documented_commands():
    return [pytest.param(argv, id=f"{page.name}:{number}")
            for page in PAGES for number, argv in shell_commands(page.read_text())]


def parse(argv: list[str]):
    """The parsed arguments and the overrides of ``argv``, or a failed test with argparse's message."""
    parser, err = build_parser(), io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            args, extra = parser.parse_known_args(argv)
    except SystemExit as exc:
        if exc.code:
            pytest.fail(f"seqrl {shlex.join(argv)}: {err.getvalue().strip().splitlines()[-1]}")
        return None, [], []
    overrides = [*(getattr(args, "overrides", None) or []), *(a for a in extra if "=" in a and not a.startswith("-"))]
    stray = [a for a in extra if a not in overrides]
    assert not stray, f"seqrl {shlex.join(argv)}: unrecognized arguments {stray}"
    return args, overrides, _command_keys(_chosen_parser(parser, argv))


def test_the_pages_show_commands():
    # the extraction itself: README's tour alone has more than a dozen
    readme = shell_commands((REPO / "README.md").read_text())
    assert len(readme) > 12 and readme[0][1] == ["quickstart"]  # after `python -m pip install -e . &&`
    text = ("```bash\nseqrl train dt/x \\\n  train.steps=5  # note\nseqrl a [--b]\ncd x && seqrl c | head\n```\n"
            "seqrl d\n```python\nseqrl e\n```\n")
    assert shell_commands(text) == [(2, ["train", "dt/x", "train.steps=5"]), (5, ["c"])]


@pytest.mark.parametrize("argv", documented_commands())
def test_documented_command_parses(argv):
    args, overrides, keys = parse(argv)
    if args is None:  # --help, --version
        return
    unknown = [o for o in overrides if o.split("=", 1)[0] not in keys]
    assert not unknown, f"seqrl {shlex.join(argv)}: {unknown} are not keys of this command"
    config = getattr(args, "config", None)
    if args.command == "train" and config and (CONFIGS_DIR / f"{config}.yaml").is_file():
        load_config(config, overrides)  # the values are valid too


def test_a_wrong_documented_command_fails():
    with pytest.raises(pytest.fail.Exception, match="invalid choice: 'evl'"):
        parse(["evl", "runs/h"])
    with pytest.raises(AssertionError, match="unrecognized arguments"):
        parse(["eval", "runs/h", "--nope"])


def api_names(text: str) -> set[str]:
    return {name for language, _, line in code_blocks(text) if language == "python"
            for name in re.findall(r"\bseqrl\.(\w+)", line.split("#")[0])}


def test_documented_api_names_exist():
    names = set().union(*(api_names(page.read_text()) for page in PAGES))
    assert {"train", "load_config", "evaluate_checkpoint"} <= names
    assert not sorted(n for n in names if not hasattr(seqrl, n))
