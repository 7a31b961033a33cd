"""``safetyd`` command line (SPEC section 7).

Each subcommand lives in ``safetyd/commands/<name>.py`` with ``add_parser``
and ``run``.  Bad input is refused with one line per problem and exit code
2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from safetyd.errors import ConfigError

COMMANDS = ("demo", "replay", "check", "run", "servo", "campaign")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's usage errors are bad input: exit 2
        self.print_usage(sys.stderr)
        print(f"safetyd: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="safetyd", description="Safety supervisor for a robot arm among people, "
                "watching them with fisheye cameras.  A supervisory layer implementing ISO/TS 15066 "
                "speed and separation monitoring above a certified robot controller; not a certified device.")
    from safetyd import __version__
    p.add_argument("--version", action="version", version=f"safetyd {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        mod = importlib.import_module(f"safetyd.commands.{name}")
        sp = mod.add_parser(sub)
        sp.set_defaults(_run=mod.run)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except ConfigError as e:
        for issue in e.issues:
            print(str(issue), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # the reader went away (`| head`): no "internal error", the shell's code for it
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # no second error at exit
        except (OSError, ValueError, AttributeError):
            pass
        return 141
    except Exception as e:  # never a traceback for the user; SAFETYD_DEBUG=1 shows it
        if os.environ.get("SAFETYD_DEBUG"):
            raise
        print(f"safetyd: internal error: {type(e).__name__}: {e} (set SAFETYD_DEBUG=1 for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
