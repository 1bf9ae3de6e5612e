"""Entry-point script of the frozen brdflab bundle (PyInstaller runs this, not a console script).

The same as the ``brdflab`` console script (``app.cli.main:main``); ``freeze_support`` keeps a
frozen child process (should a dependency ever spawn one) from re-running the CLI.
"""

import multiprocessing
import sys

from app.cli.main import main

if __name__ == "__main__":
    multiprocessing.freeze_support()
    sys.exit(main())
