"""``python -m activehof.cli`` (as ``torchrun ... -m activehof.cli train`` launches it)."""

from activehof.cli import main

raise SystemExit(main())
