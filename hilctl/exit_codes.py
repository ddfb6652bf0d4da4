"""Exit statuses of ``hilctl`` (a contract: scripts branch on them).

``TABLE`` is the one table: ``hilctl --help`` prints it, the README's "Exit status" table repeats
it, and ``tests/reliability/test_cli_tools.py`` holds the three to each other.
"""

EXIT_OK = 0  # clean run (also after stop / Ctrl-C), valid profile
EXIT_INPUT = 1  # bad input: profile, arguments, unreadable log, missing extra
EXIT_USAGE = 2  # the command line itself is wrong (argparse)
EXIT_FAULT = 3  # a fault ended the run: watchdog trip, drive fault, comm loss (drives ESTOPped)
EXIT_ERROR = 4  # an error outside a clean run: bus cannot be opened, recorder failed, a bug
EXIT_UNSAFE = 5  # a fault ended the run and a drive was not seen reach its safe state (check the arm)

#: (code, meaning) of every status, in order
TABLE = (
    (EXIT_OK, "clean: the run completed (also after stop / Ctrl-C), the profile is valid"),
    (EXIT_INPUT, "bad input: a profile, a value, an unreadable or missing log, a missing extra"),
    (EXIT_USAGE, "usage: the command line does not parse (unknown command or flag)"),
    (EXIT_FAULT, "fault: a watchdog trip, drive fault or comm loss ended the run; the drives were seen safe"),
    (EXIT_ERROR, "error outside the loop: the bus cannot be opened, the recorder failed, a bug"),
    (EXIT_UNSAFE, "fault, and a drive was not seen reach its safe state: check the arm"),
)


def help_text() -> str:
    """The table as ``--help`` prints it."""
    return "exit status:\n" + "\n".join(f"  {code}  {meaning}" for code, meaning in TABLE)
