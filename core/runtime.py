"""Process-wide torch settings that the engine relies on for speed on a CPU."""

from __future__ import annotations

import torch


def configure_torch(threads: int | None = None) -> None:
    """Flush denormals and, if asked, fix the intra-op thread count.

    φ's softplus(β=100) drives exp(−β|z|) into the denormal range all the time; without
    flushing, those values make element-wise ops (and so a training step) several times
    slower on x86. Calling this again is harmless.
    """
    torch.set_flush_denormal(True)
    if threads:
        torch.set_num_threads(int(threads))
