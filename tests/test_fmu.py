"""The FMU: fmpy validates, dumps, simulates and steps it; its variables follow the contract; illegal call
sequences get fmi2Error (or a NULL instance) with a log message, never a crash; instances are independent."""

from __future__ import annotations

import ctypes
import io
import re
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from contextlib import redirect_stdout

import numpy as np
import pytest

from test_export_support import GENERATED, SAMPLE_TREE, c_compiler, fmu_platform
from treegen import tree as tree_mod
from treegen.export import export
from treegen.export.fmu import guid

OK, ERROR = 0, 3
FMI2_CO_SIMULATION_FUNCTIONS = [f"fmi2{name}" for name in """
    GetTypesPlatform GetVersion SetDebugLogging Instantiate FreeInstance SetupExperiment EnterInitializationMode
    ExitInitializationMode Terminate Reset GetReal GetInteger GetBoolean GetString SetReal SetInteger SetBoolean
    SetString GetFMUstate SetFMUstate FreeFMUstate SerializedFMUstateSize SerializeFMUstate DeSerializeFMUstate
    GetDirectionalDerivative SetRealInputDerivatives GetRealOutputDerivatives DoStep CancelStep GetStatus
    GetRealStatus GetIntegerStatus GetBooleanStatus GetStringStatus""".split()]
CO_SIMULATION, MODEL_EXCHANGE = 1, 0


@pytest.fixture(scope="module")
def built(sample_fmu, tmp_path_factory):
    """The sample tree's FMU (conftest builds it once per session), and that FMU unpacked."""
    fmu_platform()
    unzipped = tmp_path_factory.mktemp("fmu") / "unzipped"
    zipfile.ZipFile(sample_fmu).extractall(unzipped)
    return {"fmu": sample_fmu, "dir": unzipped, "tree": tree_mod.load(SAMPLE_TREE)}


def test_fmu_is_written_as_name_dot_fmu_with_the_expected_members(built):
    assert built["fmu"].name == "treegen_controller.fmu"
    names = sorted(zipfile.ZipFile(built["fmu"]).namelist())
    assert names == ["binaries/linux64/treegen_controller.so", "modelDescription.xml", "sources/config.h",
                     "sources/fmi2_slave.c", "sources/treegen_controller.c", "sources/treegen_controller.h"]
    assert not any(n.startswith("sources/fmi2Function") or "TypesPlatform" in n for n in names)


def test_fmpy_validates_and_dumps_it(built):
    from fmpy import dump
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(built["fmu"])) == []
    text = io.StringIO()
    with redirect_stdout(text):
        dump(str(built["fmu"]))
    assert "Co-Simulation" in text.getvalue() and "force" in text.getvalue()


def test_the_variables_follow_the_contract(built):
    tree = built["tree"]
    root = ET.parse(built["dir"] / "modelDescription.xml").getroot()
    assert root.get("fmiVersion") == "2.0" and root.get("guid") == guid(tree.sha256)
    variables = root.find("ModelVariables").findall("ScalarVariable")
    force = variables[0]
    assert (force.get("name"), force.get("valueReference"), force.get("causality")) == ("force", "0", "output")
    for k, (var, name) in enumerate(zip(variables[1:], tree.inputs), start=1):
        assert (var.get("name"), var.get("valueReference"), var.get("causality"), var.get("variability")) == \
               (name, str(k), "input", "continuous")
        assert float(var.find("Real").get("start")) == 0.0
    used = sorted({i for nd in tree.nodes if not nd.is_leaf for i, _ in tree.features[nd.feature].terms})
    unknown = root.find("ModelStructure/Outputs/Unknown")
    assert unknown.get("index") == "1" and unknown.get("dependencies").split() == [str(i + 2) for i in used]
    files = [f.get("name") for f in root.find("CoSimulation/SourceFiles")]
    assert files == ["fmi2_slave.c", "treegen_controller.c"]


def test_the_guid_comes_from_one_place(built):
    config = (built["dir"] / "sources" / "config.h").read_text()
    assert f'#define MODEL_GUID "{guid(built["tree"].sha256)}"' in config
    assert config.count("{") - config.count("}") == 0


def test_only_the_fmi_functions_are_exported(built):
    so = built["dir"] / "binaries" / "linux64" / "treegen_controller.so"
    nm = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True)
    if nm.returncode != 0:
        pytest.skip("nm is not available")
    symbols = [line.split()[-1] for line in nm.stdout.splitlines() if line.split()[-2] in "TtDdBbRr"]
    assert sorted(symbols) == sorted(FMI2_CO_SIMULATION_FUNCTIONS)


def test_the_wrapper_compiles_clean_with_strict_flags(built, tmp_path):
    from treegen.export.fmu import fmi2_headers

    src = built["dir"] / "sources"
    cmd = [c_compiler(), "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion",
           "-Wstrict-prototypes", "-Wmissing-prototypes", "-O2", "-fPIC", "-shared", f"-I{src}", f"-I{fmi2_headers()}",
           str(src / "fmi2_slave.c"), str(src / "treegen_controller.c"), "-o", str(tmp_path / "strict.so")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_simulate_fmu_on_an_input_table(built):
    """fmpy.simulate_fmu with a table whose rows fall on the communication points: force answers each row."""
    from fmpy import simulate_fmu

    tree = built["tree"]
    rng = np.random.default_rng(5)
    n = 25
    states = rng.normal(size=(n, 4)) * [0.3, 0.05, 0.3, 0.3]
    table = np.zeros(n, dtype=[("time", float)] + [(name, float) for name in tree.inputs])
    table["time"] = np.arange(n) * 0.04
    for k, name in enumerate(tree.inputs):
        table[name] = states[:, k]
    result = simulate_fmu(str(built["fmu"]), start_time=0.0, stop_time=(n - 1) * 0.04, output_interval=0.04,
                          input=table, output=["force"])
    assert len(result) == n
    # fmpy records after each step, with the inputs of the step's start applied: row k answers row k - 1
    # (and the first record answers row 0 at initialisation)
    expected = tree.predict(states)
    assert result["force"][0] == expected[0]
    assert np.array_equal(result["force"][1:], expected[:-1])


def test_fmu2slave_steps_with_no_delay(built):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    tree = built["tree"]
    md = read_model_description(str(built["fmu"]))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(built["dir"]), modelIdentifier="treegen_controller",
                    instanceName="stepper")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    assert fmu.getReal([0])[0] == tree.predict([[0.0] * 4])[0]  # start values 0
    fmu.exitInitializationMode()
    rng = np.random.default_rng(8)
    t = 0.0
    for step, s in enumerate(rng.normal(size=(200, 4)) * [0.3, 0.05, 0.3, 0.3]):
        fmu.setReal([1, 2, 3, 4], list(s))
        expected = tree.predict([s])[0]
        assert fmu.getReal([0])[0] == expected  # right after setReal, before any step
        h = [0.04, 0.001, 1.0, 0.0][step % 4]
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        t += h
        assert fmu.getReal([0, 1, 2, 3, 4]) == [expected, *s]
    fmu.terminate()
    fmu.freeInstance()


# --- low-level: illegal sequences ----------------------------------------------------------------------------
class Raw:
    """The FMU's shared library through ctypes, with callbacks that record every log message."""

    def __init__(self, unzipped):
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                               fmi2CallbackLoggerTYPE)

        self.lib = ctypes.CDLL(str(unzipped / "binaries" / "linux64" / "treegen_controller.so"))
        self.md_guid = ET.parse(unzipped / "modelDescription.xml").getroot().get("guid")
        self.messages = []
        libc = ctypes.CDLL(None)
        libc.calloc.restype, libc.calloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t, ctypes.c_size_t]
        libc.free.argtypes = [ctypes.c_void_p]

        def logger(env, name, status, category, message):
            self.messages.append((status, message.decode()))

        self._keep = [fmi2CallbackLoggerTYPE(logger), fmi2CallbackAllocateMemoryTYPE(libc.calloc),
                      fmi2CallbackFreeMemoryTYPE(libc.free)]
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger, self.callbacks.allocateMemory, self.callbacks.freeMemory = self._keep
        self.no_memory = fmi2CallbackFunctions()
        self.no_memory.logger = self._keep[0]
        self.no_logger = fmi2CallbackFunctions()
        self.no_logger.allocateMemory, self.no_logger.freeMemory = self._keep[1:]
        v, p, u, d, i, sz = ctypes.c_void_p, ctypes.c_char_p, ctypes.c_uint, ctypes.c_double, ctypes.c_int, ctypes.c_size_t
        sig = {
            "fmi2Instantiate": ([p, i, p, p, v, i, i], v),
            "fmi2FreeInstance": ([v], None),
            "fmi2SetupExperiment": ([v, i, d, d, i, d], i),
            "fmi2EnterInitializationMode": ([v], i), "fmi2ExitInitializationMode": ([v], i),
            "fmi2Terminate": ([v], i), "fmi2Reset": ([v], i),
            "fmi2GetReal": ([v, v, sz, v], i), "fmi2SetReal": ([v, v, sz, v], i),
            "fmi2GetInteger": ([v, v, sz, v], i), "fmi2SetBoolean": ([v, v, sz, v], i),
            "fmi2DoStep": ([v, d, d, i], i), "fmi2GetFMUstate": ([v, v], i), "fmi2CancelStep": ([v], i),
            "fmi2GetBooleanStatus": ([v, i, v], i), "fmi2GetRealStatus": ([v, i, v], i),
            "fmi2GetStatus": ([v, i, v], i), "fmi2GetIntegerStatus": ([v, i, v], i),
            "fmi2GetStringStatus": ([v, i, v], i), "fmi2SetDebugLogging": ([v, i, sz, v], i),
            "fmi2GetVersion": ([], p), "fmi2GetTypesPlatform": ([], p),
        }
        for name, (args, res) in sig.items():
            fn = getattr(self.lib, name)
            fn.argtypes, fn.restype = args, res

    def instantiate(self, name=b"raw", kind=CO_SIMULATION, guid_text=None, callbacks="default"):
        cb = {"default": ctypes.byref(self.callbacks), "none": None, "no_memory": ctypes.byref(self.no_memory),
              "no_logger": ctypes.byref(self.no_logger)}[callbacks]
        g = self.md_guid.encode() if guid_text is None else guid_text
        return self.lib.fmi2Instantiate(name, kind, g, b"file:///nowhere", cb, 0, 0)

    def ready(self):
        c = self.instantiate()
        assert c
        assert self.lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
        assert self.lib.fmi2EnterInitializationMode(c) == OK
        assert self.lib.fmi2ExitInitializationMode(c) == OK
        return c

    def set(self, c, vrs, values):
        return self.lib.fmi2SetReal(c, (ctypes.c_uint * len(vrs))(*vrs), len(vrs), (ctypes.c_double * len(vrs))(*values))

    def get(self, c, vrs):
        out = (ctypes.c_double * len(vrs))()
        status = self.lib.fmi2GetReal(c, (ctypes.c_uint * len(vrs))(*vrs), len(vrs), out)
        return status, list(out)

    def last_error(self):
        assert self.messages and self.messages[-1][0] == ERROR
        return self.messages[-1][1]


@pytest.fixture()
def raw(built):
    return Raw(built["dir"])


def test_version_and_platform(raw):
    assert raw.lib.fmi2GetVersion() == b"2.0" and raw.lib.fmi2GetTypesPlatform() == b"default"


def test_get_before_initialisation_is_an_error(raw):
    c = raw.instantiate()
    assert raw.get(c, [0])[0] == ERROR
    assert "fmi2GetReal: not allowed in state instantiated" in raw.last_error()
    raw.lib.fmi2FreeInstance(c)


@pytest.mark.parametrize("vr, why", [(0, "is the output force and cannot be set"), (5, "is not a value reference"),
                                     (4294967295, "is not a value reference")])
def test_setting_a_non_input_is_an_error_and_changes_nothing(raw, built, vr, why):
    c = raw.ready()
    assert raw.set(c, [1, vr], [0.5, 1.0]) == ERROR
    assert why in raw.last_error()
    assert raw.get(c, [1])[1] == [0.0]  # the valid part of the refused call was not applied either
    raw.lib.fmi2FreeInstance(c)


def test_instantiate_refuses_bad_arguments_without_crashing(raw):
    assert not raw.instantiate(guid_text=b"{00000000-0000-0000-0000-000000000000}")
    assert "wrong GUID" in raw.last_error()
    assert not raw.instantiate(guid_text=b"")
    assert not raw.instantiate(kind=MODEL_EXCHANGE)
    assert "Co-Simulation only" in raw.last_error()
    assert not raw.instantiate(name=b"")
    assert "instanceName" in raw.last_error()
    assert not raw.instantiate(name=None)
    assert not raw.instantiate(callbacks="none")  # nothing to log to: NULL, no crash
    assert not raw.instantiate(callbacks="no_logger")
    count = len(raw.messages)
    assert not raw.instantiate(callbacks="no_memory")
    assert len(raw.messages) == count + 1 and "allocateMemory" in raw.last_error()


def test_calls_on_a_null_instance_return_error(raw):
    assert raw.get(None, [0])[0] == ERROR
    assert raw.lib.fmi2DoStep(None, 0.0, 0.04, 1) == ERROR
    assert raw.lib.fmi2EnterInitializationMode(None) == ERROR
    raw.lib.fmi2FreeInstance(None)


@pytest.mark.parametrize("sequence", ["step_before_init", "exit_without_enter", "negative_step", "nan_step",
                                      "terminate_twice", "step_after_terminate", "fmu_state", "cancel",
                                      "wrong_time", "integer", "null_vr", "setup_after_init", "bad_log_category"])
def test_illegal_sequences_get_fmi2error_and_a_message(raw, sequence):
    lib = raw.lib
    c = raw.instantiate() if sequence in ("step_before_init", "exit_without_enter") else raw.ready()
    if sequence == "step_before_init":
        status = lib.fmi2DoStep(c, 0.0, 0.04, 1)
    elif sequence == "exit_without_enter":
        status = lib.fmi2ExitInitializationMode(c)
    elif sequence == "negative_step":
        status = lib.fmi2DoStep(c, 0.0, -0.04, 1)
    elif sequence == "nan_step":
        status = lib.fmi2DoStep(c, 0.0, float("nan"), 1)
    elif sequence == "terminate_twice":
        assert lib.fmi2Terminate(c) == OK
        status = lib.fmi2Terminate(c)
    elif sequence == "step_after_terminate":
        assert lib.fmi2Terminate(c) == OK
        status = lib.fmi2DoStep(c, 0.0, 0.04, 1)
        assert raw.get(c, [0])[0] == OK  # values can still be read after an error
    elif sequence == "fmu_state":
        state = ctypes.c_void_p()
        status = lib.fmi2GetFMUstate(c, ctypes.byref(state))
    elif sequence == "cancel":
        status = lib.fmi2CancelStep(c)
    elif sequence == "wrong_time":
        assert lib.fmi2DoStep(c, 0.0, 0.04, 1) == OK
        status = lib.fmi2DoStep(c, 0.08, 0.04, 1)  # the instance is at 0.04: a skipped step is refused
        assert "currentCommunicationPoint" in raw.last_error()
    elif sequence == "integer":
        assert lib.fmi2GetInteger(c, None, 0, None) == OK  # an empty request is fine
        value = ctypes.c_int()
        status = lib.fmi2GetInteger(c, (ctypes.c_uint * 1)(0), 1, ctypes.byref(value))
    elif sequence == "null_vr":
        status = lib.fmi2GetReal(c, None, 1, (ctypes.c_double * 1)())
    elif sequence == "setup_after_init":
        status = lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0)
    else:
        names = (ctypes.c_char_p * 1)(b"logEverything")
        status = lib.fmi2SetDebugLogging(c, 1, 1, names)
    assert status == ERROR
    assert raw.last_error().startswith("fmi2")
    assert "%" not in raw.last_error()
    # after an error the instance is in the error state: stepping is refused, reset brings it back
    assert lib.fmi2DoStep(c, 0.0, 0.04, 1) == ERROR
    assert lib.fmi2Reset(c) == OK
    assert lib.fmi2EnterInitializationMode(c) == OK and lib.fmi2ExitInitializationMode(c) == OK
    assert lib.fmi2DoStep(c, 0.0, 0.04, 1) == OK
    lib.fmi2FreeInstance(c)


DISCARD = 2
FMI2_STATUS_KINDS = {"fmi2DoStepStatus": 0, "fmi2PendingStatus": 1, "fmi2LastSuccessfulTime": 2, "fmi2Terminated": 3}


@pytest.mark.parametrize("function, kind, value_type", [
    ("fmi2GetBooleanStatus", "fmi2Terminated", ctypes.c_int), ("fmi2GetRealStatus", "fmi2LastSuccessfulTime", ctypes.c_double),
    ("fmi2GetStatus", "fmi2DoStepStatus", ctypes.c_int), ("fmi2GetIntegerStatus", "fmi2LastSuccessfulTime", ctypes.c_int),
    ("fmi2GetStringStatus", "fmi2PendingStatus", ctypes.c_char_p)])
def test_status_functions_answer_discard_and_the_instance_stays_usable(raw, built, function, kind, value_type):
    """FMI 2.0: a status the slave cannot give is fmi2Discard; a step never pends or fails, so there is none."""
    lib, tree = raw.lib, built["tree"]
    c = raw.ready()
    assert lib.fmi2DoStep(c, 0.0, 0.04, 1) == OK
    value = value_type()
    count = len(raw.messages)
    assert getattr(lib, function)(c, FMI2_STATUS_KINDS[kind], ctypes.byref(value)) == DISCARD
    assert len(raw.messages) == count  # no error logged
    s = [0.1, -0.05, 0.2, 0.4]
    assert raw.set(c, [1, 2, 3, 4], s) == OK and raw.get(c, [0]) == (OK, [tree.predict([s])[0]])
    assert lib.fmi2DoStep(c, 0.04, 0.04, 1) == OK
    assert lib.fmi2Terminate(c) == OK
    assert getattr(lib, function)(c, FMI2_STATUS_KINDS[kind], ctypes.byref(value)) == DISCARD
    lib.fmi2FreeInstance(c)


def test_units_and_default_experiment(built):
    root = ET.parse(built["dir"] / "modelDescription.xml").getroot()
    units = {u.get("name"): u.find("BaseUnit").attrib for u in root.find("UnitDefinitions")}
    assert units == {"m": {"m": "1"}, "rad": {"rad": "1"}, "m/s": {"m": "1", "s": "-1"},
                     "rad/s": {"rad": "1", "s": "-1"}, "N": {"kg": "1", "m": "1", "s": "-2"}}
    assert root.find("DefaultExperiment").get("stepSize") == "0.04"
    got = {v.get("name"): v.find("Real").get("unit") for v in root.find("ModelVariables")}
    assert got == {"force": "N", "x": "m", "theta": "rad", "x_dot": "m/s", "theta_dot": "rad/s"}


def test_instances_in_one_process_are_independent(raw, built):
    tree = built["tree"]
    a, b = raw.ready(), raw.ready()
    sa, sb = [0.1, 0.08, 0.2, 0.5], [-0.1, -0.08, -0.2, -0.5]
    assert raw.set(a, [1, 2, 3, 4], sa) == OK and raw.set(b, [1, 2, 3, 4], sb) == OK
    assert raw.get(a, [0])[1][0] == tree.predict([sa])[0]
    assert raw.get(b, [0])[1][0] == tree.predict([sb])[0]
    assert raw.set(b, [2], [float("nan")]) == OK
    assert raw.lib.fmi2Terminate(a) == OK and raw.get(b, [0])[1][0] == tree.predict([[*sb[:1], np.nan, *sb[2:]]])[0]
    assert raw.get(a, [0])[1][0] == tree.predict([sa])[0]  # a terminated instance still answers its last inputs
    raw.lib.fmi2FreeInstance(a)
    assert raw.lib.fmi2DoStep(b, 0.0, 0.04, 1) == OK
    raw.lib.fmi2FreeInstance(b)


def test_nan_and_inf_inputs_get_the_tree_answer(raw, built):
    tree = built["tree"]
    c = raw.ready()
    for s in ([np.nan] * 4, [np.inf, -np.inf, np.nan, 1.0], [0.0, np.inf, 0.0, -np.inf], [1e39, -1e39, 0.0, 0.0]):
        assert raw.set(c, [1, 2, 3, 4], s) == OK
        assert raw.get(c, [0])[1][0] == tree.predict([s])[0]
    raw.lib.fmi2FreeInstance(c)


def test_generated_fmu_matches_its_tree(tmp_path):
    """The committed generated/fmu answers generated/tree.json (its binary is the committed one)."""
    from fmpy.validation import validate_fmu

    fmu_platform()
    fmu = GENERATED / "fmu" / "treegen_controller.fmu"
    assert validate_fmu(str(fmu)) == []
    zipfile.ZipFile(fmu).extractall(tmp_path)
    raw = Raw(tmp_path)
    tree = tree_mod.load(GENERATED / "tree.json")
    assert raw.md_guid == guid(tree.sha256)
    c = raw.ready()
    for s in np.random.default_rng(2).normal(size=(500, 4)) * [0.3, 0.05, 0.3, 0.3]:
        raw.set(c, [1, 2, 3, 4], list(s))
        assert raw.get(c, [0])[1][0] == tree.predict([s])[0]
    raw.lib.fmi2FreeInstance(c)
    assert re.fullmatch(r"\{[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}\}", raw.md_guid)
