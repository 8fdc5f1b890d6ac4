"""Two ways to run the ``swreg`` command line in tests: in this process, or as a user would.

:func:`run_cli` calls :func:`cosim.cli.main` in this process (fast; monkeypatching works);
:func:`run_swreg` starts ``python -m cosim`` in a fresh interpreter (what a user sees: start-up,
exit code, nothing shared with the test process).
"""

import io
import re
import subprocess
import sys


def run_cli(*args, capsys=None):
    """Run the command line in this process.

    Parameters
    ----------
    *args
        The arguments (any objects; passed as ``str``).
    capsys : pytest fixture, optional
        When given, what the run wrote on stderr is returned (else ``""``).

    Returns
    -------
    (code, stdout, stderr)
    """
    from cosim.cli import main

    out = io.StringIO()
    code = main([str(a) for a in args], out=out)
    err = capsys.readouterr().err if capsys is not None else ""
    return code, out.getvalue(), err


def run_swreg(*args, cwd=None, env=None, timeout=600):
    """Run ``python -m cosim ARGS`` in a new process; returns the :class:`subprocess.CompletedProcess` (text)."""
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=timeout, check=False)


def cli_commands(capsys):
    """The sub-command names, as ``swreg --help`` lists them to a user (in their order)."""
    import pytest

    from cosim.cli import main

    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    block = text.split("COMMAND\n", 1)[1].split("\n\n")[0] + "\n"  # one command a line, its help indented deeper
    return re.findall(r"^ {4}(\w[\w-]*)\s", block, flags=re.M)
