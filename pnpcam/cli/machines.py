"""``pnpcam machines`` and ``pnpcam machines show``: the machine profiles."""

from __future__ import annotations

import json
from pathlib import Path

import click

from pnpcam.cli.common import dialects_dir_option, errors_to_exit, machines_dir_option
from pnpcam.errors import PnpcamError


@click.group("machines", invoke_without_command=True)
@machines_dir_option
@dialects_dir_option
@click.pass_context
def machines_cmd(ctx: click.Context, machines_dirs: tuple[Path, ...], dialects_dirs: tuple[Path, ...]) -> None:
    """List machine profiles and where each came from."""
    from pnpcam.machine.profile import list_profiles, load_profile

    ctx.obj = (machines_dirs, dialects_dirs)
    if ctx.invoked_subcommand is not None:
        return
    with errors_to_exit():
        for name, path in list_profiles(machines_dirs):
            try:
                prof = load_profile(str(path), machines_dirs, dialects_dirs)
                click.echo(f"{name:22s} {prof.dialect.name:9s} {prof.description}  [{path}]")
            except PnpcamError as exc:
                click.echo(f"{name:22s} INVALID   {exc}  [{path}]")


@machines_cmd.command("show")
@click.argument("name")
@click.pass_context
def machines_show(ctx: click.Context, name: str) -> None:
    """Print the resolved profile NAME (after `extends`) as TOML-like text."""
    from dataclasses import asdict

    from pnpcam.machine.profile import load_profile

    machines_dirs, dialects_dirs = ctx.obj
    with errors_to_exit():
        prof = load_profile(name, machines_dirs, dialects_dirs)
        doc = asdict(prof)
        doc["dialect"] = f"{prof.dialect.name} ({prof.dialect.path})"
        click.echo(f"# {prof.name} from {prof.source}" + (f" (extends {prof.extends})" if prof.extends else ""))
        for k, v in doc.items():
            if k in ("source", "extends"):
                continue
            click.echo(f"{k} = {json.dumps(v, ensure_ascii=False, default=str)}")
        click.echo(f"vacuum_on = {json.dumps(prof.vacuum_lines(True))}")
        click.echo(f"vacuum_off = {json.dumps(prof.vacuum_lines(False))}")
