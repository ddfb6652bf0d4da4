"""Exit statuses of ``hilctl`` (a contract: scripts branch on them)."""

EXIT_OK = 0  # clean run (also after stop / Ctrl-C), valid profile
EXIT_INPUT = 1  # bad input: profile, arguments, unreadable log
EXIT_FAULT = 3  # a fault ended the run: watchdog trip, drive fault, comm loss (drives ESTOPped)
EXIT_ERROR = 4  # an error outside a clean run: bus cannot be opened, recorder failed, a bug
EXIT_UNSAFE = 5  # a fault ended the run and a drive was not seen reach its safe state (check the arm)
