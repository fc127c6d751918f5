"""The one policy for what may reach emitted code: how a number is printed, which names are safe, how code is indented.

Every number in every exported file goes through `number`; every name through `identifier`; every IEEE bit
pattern through `bits_literal`; nested code is indented by INDENT[language] per level.
"""

from __future__ import annotations

import keyword
import math
import re
import struct

from treegen.errors import TreegenError

# A name that is a valid identifier in Python, C99 and an FMI 2.0 flat variable name, and that cannot close a
# comment, start a preprocessor line or break out of an XML attribute.
SAFE_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,62}")

C_KEYWORDS = frozenset("""
    auto break case char const continue default do double else enum extern float for goto if inline int long
    register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while
    _Bool _Complex _Imaginary bool true false NULL asm fortran main
""".split())

# Names the generated code itself uses as locals, parameters or module globals.
GENERATED_NAMES = frozenset("""
    obs act explain feature_values path nodes n node values value left right bound threshold missing_left
    clip rounded law nan_value product
    float int len map range tuple list dict str bool isinstance None True False
    TREE_SHA256 TREEGEN_VERSION INPUTS FEATURES ACTION ACTION_LOW ACTION_HIGH
""".split())


# Macros of <float.h> (which the C includes) and the FMI namespace: a local of that name would be replaced.
RESERVED_PREFIXES = ("FLT_", "DBL_", "LDBL_", "DECIMAL_DIG", "fmi2", "FMI2", "MODEL_")

# One nesting level: PEP 8's four spaces in Python; two in C, where a depth-13 if-chain would otherwise be
# more indentation than code.
INDENT = {"py": "    ", "c": "  "}


def number(x: float) -> str:
    """The exact text of a float64 for Python, C99 and XML: the shortest repr that reads back to the same bits.

    Non-finite values never reach emitted code: they would print as `inf`/`nan`, which is not a literal in C.
    """
    v = float(x)
    if not math.isfinite(v):
        raise TreegenError(f"refusing to print the non-finite number {v!r} into emitted code")
    text = repr(v)  # Python's repr is the shortest round-trip form and always holds '.' or 'e'
    assert float(text) == v and ("." in text or "e" in text)
    return text


def bits_literal(x: float) -> str:
    """A float64's IEEE bit pattern as a C99 unsigned long long literal (NaN and inf need no library macro)."""
    return f"0x{struct.unpack('<Q', struct.pack('<d', float(x)))[0]:x}ULL"


def identifier(name: str, where: str, reserved_prefixes: tuple[str, ...] = ()) -> str:
    """name, if it is safe to emit as an identifier in every target; otherwise a TreegenError naming `where`."""
    if not isinstance(name, str) or not SAFE_NAME.fullmatch(name):
        raise TreegenError(f"{where}: {name!r} is not a safe name to emit (it must match "
                           f"{SAFE_NAME.pattern}: a letter, then letters, digits or '_', at most 63 characters)")
    if keyword.iskeyword(name) or name in C_KEYWORDS or name in GENERATED_NAMES \
            or name.startswith(RESERVED_PREFIXES + tuple(reserved_prefixes)):
        raise TreegenError(f"{where}: {name!r} is reserved in Python, C or the generated code; rename it")
    return name
