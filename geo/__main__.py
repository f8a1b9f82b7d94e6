import sys
from pathlib import Path


def _device_directory(argv) -> bool:
    """``geo cad DIR``: DIR an existing directory (an ehd_reduced design output), not a scene file."""
    if len(argv) < 2 or argv[0] != "cad":
        return False
    positional = [a for i, a in enumerate(argv[1:], 1) if not a.startswith("-")
                  and not (argv[i - 1] in ("--out", "--width-mm", "--chord-tol-mm"))]
    return bool(positional) and Path(positional[0]).is_dir()


if _device_directory(sys.argv[1:]):
    from .cad import device_main

    sys.exit(device_main(sys.argv[2:]))

from .cli import main  # noqa: E402

sys.exit(main())
