"""Load the MPI library with global symbols before the extension module.

Open MPI opens its components as plug-ins that look up MPI's own symbols;
a Python extension is loaded with local symbols, so MPI is loaded globally
first (as mpi4py does). Without an MPI library this does nothing: the
extension's own link then reports what is missing.
"""

import ctypes
import os


def preload_mpi():
    mode = getattr(os, "RTLD_GLOBAL", ctypes.RTLD_GLOBAL) | getattr(os, "RTLD_NOW", 2)
    for name in ("libmpi.so.40", "libmpi.so.12", "libmpi.so"):
        try:
            ctypes.CDLL(name, mode=mode)
            return name
        except OSError:
            continue
    return None


preload_mpi()
