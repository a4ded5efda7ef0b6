"""`cocarry`: the one console script. Each sub-command's module is imported only when it runs."""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import logging
import os
import signal
import sys
import threading
from dataclasses import dataclass

from protocol.session import Unreachable


@dataclass(frozen=True)
class Command:
    """A sub-command: its module and the names of that module's two functions."""

    module: str
    help: str
    add_args: str = "add_args"  # add_args(parser): the sub-command's flags
    run: str = "run"  # run(args) -> exit status


COMMANDS: dict[str, Command] = {
    "up": Command("services.launcher", "start the router, simulator, controller and web UI; print the UI address"),
    "router": Command("services.router", "run a zenoh router (a Python session in router mode)"),
    "secure-init": Command("services.security", "make (or reuse) a secured rig's CA, certificates, credentials "
                           "and per-role zenoh configurations in DIR"),
    "sim": Command("services.simulator", "run the MuJoCo simulator service"),
    "controller": Command("services.controller", "run the controller service (admittance + FSM + walking)"),
    "ui": Command("web_ui.app", "run the viser web UI"),
    "watch": Command("tools.watch", "print live decoded messages and per-key rates"),
    "lead": Command("tools.lead", "lead the robot from a scripted profile"),
    "estop": Command("tools.estop", "engage the controller's emergency stop (--release lets it follow again)"),
    "record": Command("tools.record", "record every message of a rig into an MCAP file",
                      add_args="add_record_args", run="run_record"),
    "replay": Command("tools.record", "republish a recording", add_args="add_replay_args", run="run_replay"),
    "export": Command("tools.foxglove", "rewrite a recording in the form Foxglove opens (JSON, FrameTransforms)"),
    "report": Command("tools.report", "figures and metrics from a recording"),
    "experiment": Command("tools.experiment", "run the paper's experiment and write its report"),
    "sweep": Command("tools.sweep.cli", "run many in-process trials over a grid or random search of settings"),
    "bench": Command("benchmarks.bench", "run the benchmarks; --json prints one JSON object"),
}


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    parser = argparse.ArgumentParser(
        prog="cocarry",
        description="Simulated human-humanoid collaborative carrying over zenoh (Bussy et al., IROS 2012).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers = {}
    for name, command in COMMANDS.items():
        subparsers[name] = sub.add_parser(name, help=command.help, description=command.help)
    return parser, subparsers


def main(argv: list[str] | None = None) -> int:
    # SIGUSR1 prints every thread's Python stack to stderr: what `interrupt` sends before it
    # SIGKILLs a process that did not stop, so a hang says where it was
    try:
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    except (OSError, ValueError, AttributeError):  # stderr without a file descriptor (in-process)
        pass
    rc = run_command(argv)
    if argv is None:  # a process of its own (not a call from a test): its exit must not hang
        _exit_backstop(rc, EXIT_BACKSTOP_S)
    session_module = sys.modules.get("protocol.session")  # not imported: no session was opened
    if session_module is not None and (stuck := session_module.close_stuck()):
        # a zenoh close that never returned leaves threads that would hold the exit: say so, flush
        # what was written, and leave now with the command's own status
        print(f"cocarry: {'; '.join(stuck)}; exiting without waiting for it", file=sys.stderr)
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


EXIT_BACKSTOP_S = 10.0


def _exit_backstop(rc: int, seconds: float) -> None:
    """Leave with `rc` if the interpreter has not exited `seconds` after the command returned.

    Python joins every non-daemon thread before it exits; zenoh's callback threads end only with
    their session, so a session that never finished closing would hold the exit forever. The
    timer is a daemon thread: it runs while that join waits, and dies with a normal exit."""

    def leave() -> None:
        print(f"cocarry: still not exited {seconds:g} s after the command returned; leaving now",
              file=sys.stderr, flush=True)
        os._exit(rc)

    timer = threading.Timer(seconds, leave)
    timer.daemon = True
    timer.start()


def run_command(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser, subparsers = build_parser()
    if not argv or argv[0] not in COMMANDS:
        if argv and argv[0] not in ("-h", "--help"):
            parser.print_usage(sys.stderr)
            print(f"cocarry: unknown command {argv[0]!r}; choose one of {', '.join(COMMANDS)}",
                  file=sys.stderr)
            return 2
        parser.print_help()
        return 0 if argv else 2
    name = argv[0]
    command = COMMANDS[name]
    module = importlib.import_module(command.module)
    sp = subparsers[name]
    getattr(module, command.add_args)(sp)
    args = sp.parse_args(argv[1:])
    try:
        return int(getattr(module, command.run)(args) or 0)
    except ValueError as exc:  # configuration and argument errors: a clear line, no traceback
        print(f"cocarry {name}: error: {exc}", file=sys.stderr)
        return 2
    except Unreachable as exc:
        print(f"cocarry {name}: {exc}: start one with `make up` (or `cocarry up`), or pass --connect ENDPOINT",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
