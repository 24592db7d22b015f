"""`safenav cmd`: make a command key, sign and send ground-link commands.

Exit codes of `send`: 0 accepted, 1 rejected by the vehicle, 3 no answer in time, 2 bad
input (config, key, arguments) or no broker.
"""

from __future__ import annotations

import asyncio
import json
import os
from pathlib import Path
from typing import Annotated, Any

import typer

from .command_auth import new_key
from .config import ConfigError, load_config

cmd_app = typer.Typer(help="Signed ground-link commands (MQTT).", no_args_is_help=True)
COMMANDS = ("land", "hold", "resume", "goal", "switch_mode")


@cmd_app.command("keygen")
def keygen(
    file: Annotated[Path, typer.Argument(help="key file to write (mode 0600)")],
    force: Annotated[bool, typer.Option(help="overwrite an existing file")] = False,
) -> None:
    """Write a new random 32-byte command key (64 hex digits) for mqtt.command_key_file;
    the vehicle and the ground station need the same file."""
    if file.exists() and not force:
        typer.echo(f"error: {file} exists (--force to replace it)", err=True)
        raise typer.Exit(2)
    fd = os.open(file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(new_key() + "\n")
    os.chmod(file, 0o600)
    typer.echo(f"{file}: new command key written (keep it secret; copy it to the vehicle)")


@cmd_app.command("send")
def send_cmd(
    command: Annotated[str, typer.Argument(help="land | hold | resume | goal | switch_mode")],
    config: Annotated[Path, typer.Option(help="config with the mqtt section (and key)")] = Path(
        "config/agent.yaml"
    ),
    vehicle: Annotated[str | None, typer.Option(help="vehicle id (default: the config's)")] = None,
    mode: Annotated[str | None, typer.Option(help="switch_mode: the mode")] = None,
    override: Annotated[
        bool, typer.Option(help="switch_mode: relax the mode although the battery is low")
    ] = False,
    north_m: Annotated[float | None, typer.Option(help="goal: metres north")] = None,
    east_m: Annotated[float | None, typer.Option(help="goal: metres east")] = None,
    cmd_id: Annotated[str | None, typer.Option("--id", help="your id for this command")] = None,
    wait_s: Annotated[float, typer.Option(help="seconds to wait for the answer")] = 5.0,
    print_only: Annotated[
        bool, typer.Option(help="print the signed JSON instead of publishing it")
    ] = False,
) -> None:
    """Sign a command with the config's key and publish it; print the vehicle's answer."""
    from . import groundstation

    if command not in COMMANDS:
        typer.echo(f"error: unknown command {command!r}; one of {', '.join(COMMANDS)}", err=True)
        raise typer.Exit(2)
    body: dict[str, Any] = {"cmd": command}
    for k, v in (("mode", mode), ("north_m", north_m), ("east_m", east_m), ("id", cmd_id)):
        if v is not None:
            body[k] = v
    if override:
        body["override"] = True
    try:
        cfg = load_config(config)
        vid = vehicle or cfg.vehicle.vehicle_id
        payload = groundstation.signed(cfg.mqtt, vid, body)
    except (ConfigError, ValueError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    if print_only:
        typer.echo(json.dumps(payload))
        return
    try:
        answer = asyncio.run(groundstation.send(cfg.mqtt, vid, payload, wait_s))
    except Exception as e:  # aiomqtt.MqttError, ssl errors: say so, no traceback
        typer.echo(f"error: cannot reach the broker {cfg.mqtt.host}:{cfg.mqtt.port}: {e}", err=True)
        raise typer.Exit(2) from None
    if answer is None:
        typer.echo(f"no answer from {vid} within {wait_s:g} s", err=True)
        raise typer.Exit(3)
    typer.echo(json.dumps(answer))
    raise typer.Exit(0 if answer.get("accepted") else 1)
