"""Command-line interface: parses arguments and calls the library; nothing else.

Each subcommand lives in its own module exposing ``register(subparsers)`` and ``main(args)``.
Exit status: 0 success, 2 bad input or usage (one line on stderr), 1 unexpected internal error.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

from .._version import __version__

#: Subcommand name -> module, in the order ``--help`` lists them.
COMMANDS = {
    "info": "info",
    "run": "run",
    "calibrate": "calibrate",
    "noise": "noise",
    "evaluate": "evaluate",
    "heading-cv": "heading_cv",
    "report": "report",
    "batch": "batch",
    "simulate": "simulate",
    "demo": "demo",
    "live": "live",
    "replay": "replay",
}


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors on one line (exit status 2), as the CLI contract asks; the
    subcommands' parsers are of this class too."""

    def error(self, message):  # noqa: D401 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pdrkit",
        description="Pedestrian dead reckoning from smartphone sensor recordings: "
        "steps, distance, heading and the walked path.",
    )
    parser.add_argument("--version", action="version", version=f"pdrkit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in COMMANDS.items():
        importlib.import_module(f".{modname}", __name__).register(sub)
    return parser


#: BLAS thread counts the CLI sets to 1 unless the environment already sets them.  pdrkit's linear
#: algebra is small (3 x 3 products over the samples, one banded system of ~120 unknowns per hour),
#: where OpenBLAS's worker threads only wait for each other: on the 2-core dev machine with other work
#: running, one 122 x 122 solve took 0.24 s with two threads and 0.3 ms with one, and the hour at
#: 100 Hz spent about 1 s of CPU in such waits.  Set before numpy is first imported (the CLI imports
#: it lazily); child processes (``pdrkit batch`` workers) inherit it.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _one_blas_thread() -> None:
    if "numpy" not in sys.modules:
        for name in BLAS_THREAD_VARIABLES:
            os.environ.setdefault(name, "1")


def release_freed_memory() -> None:
    """Give the heap's free pages back to the system (glibc's ``malloc_trim(0)``; nothing elsewhere).

    glibc serves arrays below its mmap threshold (which rises to the largest mapped block freed so
    far, up to 32 MiB: past one series-long array of a long recording after reading it) from the
    heap, and keeps the pages of the freed ones.  ``pdrkit run`` calls this between the pipeline
    and the outputs, whose many small objects would otherwise come on top of that retained space:
    ten hours at 100 Hz, peak resident memory 1022 -> 973 MB (the pipeline's own peak).  Memory
    placement only, never a result.
    """
    import ctypes

    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError, TypeError):  # not glibc (macOS; Windows refuses CDLL(None))
        return
    trim.argtypes = (ctypes.c_size_t,)
    trim(0)


#: Options whose value may start with '-' and is not a plain number (argparse takes
#: ``--location -37.8,144.96``, the README's form for a southern latitude, for two options).
_SIGNED_VALUE_OPTIONS = ("--location",)


def _joined_signed_values(argv: list[str]) -> list[str]:
    """``argv`` with ``OPTION -VALUE`` written ``OPTION=-VALUE`` for :data:`_SIGNED_VALUE_OPTIONS`."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        named = len(a) > 2 and any(o.startswith(a) for o in _SIGNED_VALUE_OPTIONS)  # argparse takes --loc too
        if named and i + 1 < len(argv) and re.match(r"^-[\d.]", argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    _one_blas_thread()
    parser = build_parser()
    args = parser.parse_args(_joined_signed_values(list(sys.argv[1:] if argv is None else argv)))
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    from ..errors import PdrkitError

    try:
        empty = _empty_path_argument(args)
        if empty:
            raise PdrkitError(f"{empty}: an empty path (give a folder or file name)")
        return int(args.func(args) or 0)
    except BrokenPipeError:
        # The reader of stdout went away (`pdrkit info REC | head -1`): not an error of pdrkit's nor
        # of the input.  Quiet, with the status of a process ended by SIGPIPE; stdout is pointed at
        # /dev/null so that the interpreter's last flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13
    except PdrkitError as e:
        print(f"pdrkit {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        # A path that cannot be read or written (exists as a file, not a folder, no permission, ...):
        # bad input, named, on one line.  An OSError without a file name is not about the user's
        # paths: it falls through to the internal-error branch below.
        if not e.filename:
            return _internal_error(args, e)
        print(f"pdrkit {args.command}: error: {e.filename}: {e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pdrkit: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - the one place that turns bugs into exit status 1
        return _internal_error(args, e)


#: The path arguments (argparse dest -> how the user wrote it): an empty one is refused, not taken
#: for the current folder (``pdrkit batch ""`` searched it) nor for an option not given
#: (``--profile ""`` ran on the default profile).
PATH_ARGUMENTS = {"recording": "RECORDING", "recordings": "RECORDING", "corpus": "CORPUS_DIR", "out_dir": "OUT_DIR",
                  "out": "--out", "profile": "--profile", "noise": "--noise", "mag_calibration": "--mag-calibration",
                  "docs": "--docs"}


def _empty_path_argument(args) -> str | None:
    for dest, shown in PATH_ARGUMENTS.items():
        v = getattr(args, dest, None)
        if v == "" or (isinstance(v, list) and "" in v):
            return shown
    return None


def _internal_error(args, e: Exception) -> int:
    if os.environ.get("PDRKIT_DEBUG"):
        raise e
    print(
        f"pdrkit {args.command}: internal error: {type(e).__name__}: {e} "
        "(set PDRKIT_DEBUG=1 for a traceback)",
        file=sys.stderr,
    )
    return 1
