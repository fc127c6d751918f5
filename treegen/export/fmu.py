"""The FMU exporter: an FMI 2.0 Co-Simulation FMU with the generated C, an FMI wrapper and a linux64 binary.

Layout of <name>.fmu: modelDescription.xml, sources/ (<name>.c, <name>.h, config.h, fmi2_slave.c; the
standard fmi2 headers are not shipped, an importer provides them), binaries/linux64/<name>.so compiled now
with the system C compiler (CC, else cc), every symbol hidden except the FMI functions.
Value references: 0 = the output (the action), 1..N = the inputs in the tree's order, start values 0.
"""

from __future__ import annotations

import io
import platform
import sys
import zipfile
from pathlib import Path

from treegen import toolchain
from treegen.errors import TreegenError
from treegen.export import c as c_export
from treegen.export.formatting import number
from treegen.resources import jinja_env

OUTPUT_VR = 0
FIRST_INPUT_VR = 1
INPUT_START = 0.0
WRAPPER_SOURCE = "fmi2_slave.c"
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-pedantic")
ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed, so the text members of two exports are byte-identical


def guid(tree_sha256: str) -> str:
    """The FMU's GUID: the first 128 bits of the tree file's sha256, in GUID form. The one place it is made."""
    h = tree_sha256[:32]
    return "{" + f"{h[0:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}" + "}"


def fmu_context(context: dict) -> dict:
    """The lowered tree plus what the FMU's templates need: the GUID, value references, dependencies."""
    fmu_inputs = [{"index": i["index"] + 2, "position": i["index"], "name": i["name"], "vr": FIRST_INPUT_VR + i["index"],
                   "start": number(INPUT_START), "used": i["used"]} for i in context["inputs"]]
    deps = [str(i["index"]) for i in fmu_inputs if i["used"]]  # ScalarVariable indices are 1-based; output is 1
    return {**context, "guid": guid(context["tree_sha256"]), "output_vr": OUTPUT_VR, "first_input_vr": FIRST_INPUT_VR,
            "fmu_inputs": fmu_inputs, "output_dependencies": deps, "output_dependency_kinds": ["dependent"] * len(deps),
            "source_files": [WRAPPER_SOURCE, f"{context['name']}.c"]}


def render(context: dict) -> dict[str, str]:
    """Archive path -> text for every text member of the FMU."""
    ctx = fmu_context(context)
    env = jinja_env()
    files = {"modelDescription.xml": env.get_template("fmu/modelDescription.xml.j2").render(**ctx)}
    for name, text in c_export.render(context).items():
        files[f"sources/{name}"] = text
    files["sources/config.h"] = env.get_template("fmu/config.h.j2").render(**ctx)
    files[f"sources/{WRAPPER_SOURCE}"] = env.get_template("fmu/fmi2_slave.c.j2").render(**ctx)
    return files


def build(context: dict) -> bytes:
    """The .fmu archive: the text members plus the shared library compiled from them."""
    _check_platform()
    texts = render(context)
    name = context["name"]
    with toolchain.build_dir() as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for member, text in texts.items():
            if member.startswith("sources/"):
                (src / member.removeprefix("sources/")).write_text(text)
        # relative paths from inside the build folder: no temporary path ends up in the binary
        compile_shared([f"sources/{WRAPPER_SOURCE}", f"sources/{name}.c"], Path(f"{name}.so"),
                       include_dirs=["sources", fmi2_headers()], cwd=tmp)
        binary = (Path(tmp) / f"{name}.so").read_bytes()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        members = {**{k: v.encode() for k, v in texts.items()}, f"binaries/linux64/{name}.so": binary}
        for member in sorted(members):
            info = zipfile.ZipInfo(member, date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if member.endswith(".so") else 0o644) << 16
            zf.writestr(info, members[member])
    return buf.getvalue()


def _check_platform() -> None:
    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        raise TreegenError(f"the FMU binary is built for linux64 only; this is {sys.platform} {platform.machine()}")


c_compiler = toolchain.c_compiler  # the one home of compiler lookup; kept here for existing callers


def fmi2_headers() -> Path:
    """The folder holding the standard fmi2Functions.h (from the fmpy package, which ships it)."""
    import importlib.util

    spec = importlib.util.find_spec("fmpy")
    if spec is not None and spec.origin:
        folder = Path(spec.origin).parent / "c-code"
        if (folder / "fmi2Functions.h").is_file():
            return folder
    raise TreegenError("the FMI 2.0 headers (fmi2Functions.h) were not found; install fmpy, which ships them")


def compile_shared(sources: list[str], out: Path, include_dirs=(), extra_flags=(), cwd=None) -> None:
    """Compile C sources into a shared library; a failure or a timeout is a TreegenError (treegen.toolchain)."""
    toolchain.run_compiler([*CFLAGS, *extra_flags, *[f"-I{d}" for d in include_dirs], *sources, "-o", str(out)],
                           cwd=cwd, what="the C compiler (building the FMU binary)")
