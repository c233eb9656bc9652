"""The CPU a fixture was recorded on: torch's float32 kernels (MKL, oneDNN, vectorized math)
take different code paths on Intel and AMD processors, so a policy's chunk can differ in the
last float32 bits (measured: the Intel-recorded fixture and this code on an AMD EPYC agree on
the first 40 ticks of the VLA case, then differ by up to 0.04 rad/s as the physics amplifies a
1e-7 difference). Cases without torch (Direct, the direct blend) are the same on every CPU."""

import platform


def this_cpu() -> dict[str, str]:
    """``{"vendor": ..., "model": ...}`` from /proc/cpuinfo (``platform`` elsewhere)."""
    info: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("vendor_id", "model name") and key not in info:
                    info[key] = value.strip()
    except OSError:
        pass
    return {
        "vendor": info.get("vendor_id", platform.processor()),
        "model": info.get("model name", ""),
    }
