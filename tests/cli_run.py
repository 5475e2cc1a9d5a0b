"""The command line run in-process by the tests."""

from ieho_jax import cli


def run_cli(argv) -> int:
    """``ieho-jax ARGV`` in-process: its exit status (argparse's own errors exit through
    SystemExit, whose code is returned too)."""
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return exc.code
