"""What the rest of the package asks of torch's runtime, in one place: is a CUDA device
there, how many CPU threads, and the device's memory (peak, cache).

torch is imported inside each function, so that importing this module costs nothing
and a machine without torch (or without CUDA) gets a plain answer.
"""
from __future__ import annotations

import gc


def cuda_available() -> bool:
    """True when torch is installed and sees a CUDA device (CUDA is not initialised)."""
    try:
        import torch
    except ImportError:
        return False
    return bool(torch.cuda.is_available())


def set_cpu_threads(count: int) -> None:
    """torch's intra-op CPU threads."""
    import torch

    torch.set_num_threads(count)


def reset_peak(device: str) -> None:
    """Empty the allocator's cache and restart the peak count of ``device`` (CUDA only)."""
    if device == 'cuda':
        import torch

        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()


def peak_mb(device: str) -> float | None:
    """The most memory torch allocated on ``device`` since :func:`reset_peak`, MiB; None
    for the CPU."""
    if device != 'cuda':
        return None
    import torch

    torch.cuda.synchronize()
    return torch.cuda.max_memory_allocated() / 2 ** 20


def free(device: str) -> None:
    """Collect garbage and, on CUDA, hand cached blocks back to the driver."""
    gc.collect()
    if device == 'cuda':
        import torch

        torch.cuda.empty_cache()
