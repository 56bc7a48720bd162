"""yt's field names and units for each frontend, for the seed API.

yt names a frontend's on-disk fields (Enzo's ``Density``, FLASH's ``dens``)
and aliases them to its own (``density`` in g/cm**3). The conversion is one
multiplication by a factor computed from the parameter file, reproduced
here in yt 4.4.3's floating-point order (so ``extrema`` equals yt's to the
last bit on the shared datasets). Lengths (``ds.quan``) convert through
the code length's size in cm.
"""

from .errors import InputError

# unyt's constants (its _physical_ratios): metres per parsec and per AU.
_M_PER_PC = 1.0 / (3.24077929e-23 / 1e-6)
_M_PER_AU = 1.0 / 6.68458712e-12
# yt's critical density (utilities/physical_ratios.py), g/cm**3 / h**2.
_RHO_CRIT_G_CM3_H2 = 1.8784710838431654e-29
# g/cm**3 in kg/m**3, as unyt computes its base value.
_G_CM3_BASE = 1.0 * 0.001 * 0.01**-3

_LENGTHS_CM = {
    "cm": 1.0,
    "m": 100.0,
    "km": 1e5,
    "au": _M_PER_AU * 100.0,
    "AU": _M_PER_AU * 100.0,
    "pc": _M_PER_PC * 100.0,
    "kpc": _M_PER_PC * 100.0 * 1e3,
    "Mpc": _M_PER_PC * 100.0 * 1e6,
}


class Units:
    """A dataset's field aliases and code length, from its frontend's notes."""

    def __init__(self, notes, fields):
        self.notes = dict(notes)
        fmt = self.notes.get("format", "")
        self.frontend = fmt.split()[0].lower() if fmt else "unknown"
        self.fields = list(fields)
        self.code_length_cm = None
        self.aliases = {}  # yt name -> (file field, factor, units)
        if self.frontend == "enzo":
            self._enzo()
        elif self.frontend.startswith("flash"):
            self.code_length_cm = 1.0
            self._alias("density", "dens", 1.0, "g/cm**3")
            self._alias("temperature", "temp", 1.0, "K")
            self._alias("pressure", "pres", 1.0, "dyn/cm**2")
        elif self.frontend.startswith("athena"):
            self.code_length_cm = 1.0
            self._alias("density", "rho", 1.0, "code_mass/code_length**3")
            self._alias("pressure", "press", 1.0, "code_mass/(code_length*code_time**2)")

    def _alias(self, name, field, factor, units):
        if field in self.fields:
            self.aliases[name] = (field, factor, units)

    def _enzo(self):
        n = self.notes
        if n.get("ComovingCoordinates", "0").strip() == "1":
            z = float(n["CosmologyCurrentRedshift"])
            h = float(n["CosmologyHubbleConstantNow"])
            om = float(n["CosmologyOmegaMatterNow"])
            box = float(n["CosmologyComovingBoxSize"])
            pccm = _M_PER_PC / (1.0 + z)
            mpccm_h = 1.0 * (pccm * 1e6) * (1.0 / h)
            code_length_m = box * mpccm_h
            length_cm = box * (mpccm_h / 0.01)
            urho = _RHO_CRIT_G_CM3_H2 * om * h**2 * (1.0 + z) ** 3
            code_mass_kg = urho * length_cm**3 * 0.001
            factor = (1.0 * code_mass_kg * code_length_m**-3) / _G_CM3_BASE
        elif "DensityUnits" in n and "LengthUnits" in n:
            rho, length_cm = float(n["DensityUnits"]), float(n["LengthUnits"])
            mass_g = rho * length_cm**3
            factor = (1.0 * (mass_g * 0.001) * (length_cm * 0.01) ** -3) / _G_CM3_BASE
        else:
            return
        self.code_length_cm = length_cm
        self._alias("density", "Density", factor, "g/cm**3")
        self._alias("temperature", "Temperature", 1.0, "K")

    def field(self, name):
        """``(file field or None, factor, units)`` of a yt field name; None
        when it is not one of yt's aliases (then the file's own name)."""
        if isinstance(name, tuple):
            ftype, name = name[0], name[-1]
            if ftype not in ("gas", "stream", "index", "deposit") and name not in self.aliases:
                return None, 1.0, "code"
        return self.aliases.get(name, (None, 1.0, "code"))

    def length_in_code(self, value, units):
        """``value units`` in code lengths (``unitary`` is handled by the dataset)."""
        if units in ("code_length", "dimensionless", None):
            return float(value)
        if units not in _LENGTHS_CM:
            raise InputError(f"unknown length unit '{units}' (known: code_length, unitary, {', '.join(_LENGTHS_CM)})")
        if self.code_length_cm is None:
            raise InputError(
                f"a length of {value} {units}: this dataset's code length in cm is not known; "
                "give lengths in code_length or unitary"
            )
        return float(value) * (_LENGTHS_CM[units] / self.code_length_cm)

    def take_log(self, field):
        """yt's ``take_log`` of a field: False for velocities, momenta,
        magnetic fields, potentials and other signed fields, True else."""
        name = (field[-1] if isinstance(field, tuple) else str(field)).lower()
        signed = ("velocity", "momentum", "magnetic", "potential", "vorticity", "divergence", "x-", "y-", "z-")
        return not any(s in name for s in signed)
