"""``python -m hilctl`` is ``hilctl``."""

from hilctl.cli import console

console()
