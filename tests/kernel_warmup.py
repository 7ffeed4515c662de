"""The stepping-kernel layouts the suite compiles (kernel_layouts.txt), for conftest's background warm-up."""

from __future__ import annotations

from pathlib import Path

KERNEL_LAYOUTS = Path(__file__).with_name("kernel_layouts.txt")


def kernel_layouts() -> list[str]:
    """The layout names of kernel_layouts.txt, in order (comments and blank lines left out)."""
    lines = (line.split("#", 1)[0].strip() for line in KERNEL_LAYOUTS.read_text().splitlines())
    return [line for line in lines if line]
