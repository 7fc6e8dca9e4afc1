"""What the host has to give: the memory available to a new allocation, this process's peak."""


def proc_kilobytes(path: str, field: str) -> int | None:
    """Bytes of a ``<field>: <n> kB`` line of a /proc file (``MemAvailable`` of /proc/meminfo,
    ``VmHWM`` of /proc/self/status), or None where there is no such file or line."""
    try:
        with open(path) as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (``MemAvailable``), or None where unknown."""
    return proc_kilobytes("/proc/meminfo", "MemAvailable")
