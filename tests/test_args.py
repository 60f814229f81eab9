"""Command-line options and configuration files share one validation and one wording."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from augv.app.args import add_field_option, allowed, field_type
from augv.core.config import GridConfig, PlannerConfig, load_section, read_toml, spec
from augv.core.errors import ConfigError


@dataclass(frozen=True)
class Options:
    rate: float = field(default=1.0, metadata=spec(min=0.0, max=100.0, doc="pace"))
    count: int | None = field(default=None, metadata=spec(min=1, max=10))
    mode: str = field(default="a", metadata=spec(choices=("a", "b")))
    loud: bool = False
    port: int = field(default=43113, metadata=spec(min=1, max=65535, doc="UDP port"))


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="t", exit_on_error=False)
    add_field_option(p, "--rate", Options, "rate", default=1.0)
    add_field_option(p, "--count", Options, "count")
    add_field_option(p, "--mode", Options, "mode")
    add_field_option(p, "--port", Options, "port")
    add_field_option(p, "--rows", GridConfig, "rows")
    add_field_option(p, "--loud", Options, "loud")
    return p


def file_says(tmp_path: Path, cls: type, table: str, text: str) -> str:
    path = tmp_path / "x.toml"
    path.write_text(f"[{table}]\n{text}\n")
    with pytest.raises(ConfigError) as info:
        load_section(cls, read_toml(path)[table], f"{path} [{table}]")  # type: ignore[arg-type]
    return str(info.value).split(" is invalid: ", 1)[1]


@pytest.mark.parametrize(
    ("cls", "table", "key", "flag", "file_value", "cli_value"),
    [
        (Options, "o", "port", "--port", "70000", "70000"),
        (Options, "o", "port", "--port", "0", "0"),
        (Options, "o", "port", "--port", '"x"', "x"),
        (GridConfig, "grid", "rows", "--rows", "-3", "-3"),
        (Options, "o", "rate", "--rate", "nan", "nan"),
        (Options, "o", "rate", "--rate", "-inf", "-inf"),
        (Options, "o", "rate", "--rate", "-1", "-1"),
        (Options, "o", "count", "--count", "2.5", "2.5"),
        (Options, "o", "mode", "--mode", '"c"', "c"),
    ],
)
def test_the_command_line_says_what_the_file_says(
    tmp_path: Path, cls: type, table: str, key: str, flag: str, file_value: str, cli_value: str
) -> None:
    in_file = file_says(tmp_path, cls, table, f"{key} = {file_value}")
    with pytest.raises(argparse.ArgumentError) as info:
        parser().parse_args([f"{flag}={cli_value}"])
    assert str(info.value) == f"argument {flag}: {cli_value} is invalid: {in_file}"


def test_good_values_are_converted_and_absent_ones_stay_none() -> None:
    args = parser().parse_args(["--rate", "2.5", "--count", "3", "--mode", "b", "--port", "0x10",
                                "--loud", "true"])
    assert (args.rate, args.count, args.mode, args.port, args.loud) == (2.5, 3, "b", 16, True)
    absent = parser().parse_args([])
    assert (absent.rate, absent.count, absent.mode, absent.port) == (1.0, None, None, None)


def test_help_ends_with_what_is_allowed() -> None:
    text = parser().format_help()
    assert "pace (a number from 0.0 to 100.0; default 1.0)" in " ".join(text.split())
    assert "{a,b}" in text and "UDP port (an integer from 1 to 65535)" in " ".join(text.split())
    assert allowed(PlannerConfig, "diagonal") == "one of '1', '1.4'"


def test_a_cli_value_is_the_value_a_file_would_give() -> None:
    convert = field_type(GridConfig, "rows")
    assert convert("75") == load_section(GridConfig, {"rows": 75}, "x").rows == 75
