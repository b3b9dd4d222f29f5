"""`PYTHONPATH=docs/_ext python -m pam_reference docs`: write the generated reference pages without Sphinx."""

from __future__ import annotations

import sys
from pathlib import Path

from pam_reference import write_reference

if __name__ == "__main__":
    for path in write_reference(Path(sys.argv[1] if len(sys.argv) > 1 else "docs")):
        print(path)
