"""What the benchmarks record of the CPU they ran on."""

import platform
from pathlib import Path


def cpu_fields(cpuinfo: str | None = None) -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo (or of the text ``cpuinfo``); empty where there
    is no such file."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text(errors="replace")
        except OSError:
            cpuinfo = ""
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if not sep:
            if fields:
                break  # the first processor's block is enough
            continue
        fields.setdefault(key.strip(), value.strip())
    return fields


def cpu_name(cpuinfo: str | None = None) -> str:
    """The CPU's model name, family and model numbers and widest SIMD extension (``cpu_fields``),
    e.g. "AMD EPYC, family 26 model 2, AVX-512"; without /proc/cpuinfo, the platform's processor or
    machine name ("x86_64" said nothing of a host whose kernels run 8 or 16 lanes an instruction)."""
    fields = cpu_fields(cpuinfo)
    name = fields.get("model name") or platform.processor() or platform.machine()
    parts = [name]
    if "cpu family" in fields and "model" in fields:
        parts.append(f"family {fields['cpu family']} model {fields['model']}")
    flags = set(fields.get("flags", "").split())
    simd = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else ""
    if simd:
        parts.append(simd)
    return ", ".join(parts)
