"""This process's resident memory, from ``/proc/self/status`` (Linux): what the workers report with
each task, and what an adapter can measure of its engine's own allocations; and the CPU seconds of a
process's resource usage."""

from __future__ import annotations


def status_mb(field: str) -> float | None:
    """``field`` of ``/proc/self/status`` in MB (``"VmRSS"``: resident now; ``"VmHWM"``: the peak since
    the process started or since ``/proc/self/clear_refs`` was last given 5); None where there is none."""
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) / 1024 for line in f if line.startswith(f"{field}:"))
    except (OSError, StopIteration):
        return None


def cpu_seconds(usage) -> float:
    """User + system CPU seconds of a resource usage (``resource.getrusage``'s, or ``os.wait4``'s of a child)."""
    return usage.ru_utime + usage.ru_stime
