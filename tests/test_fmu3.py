"""The FMI 3.0 Co-Simulation FMU: fmpy validates and simulates it; its variables carry units; fmi3GetFloat64 answers the
inputs set last with no delay; illegal call sequences get fmi3Error and a message, never a crash."""

from __future__ import annotations

import ctypes
import subprocess
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from test_export_support import EXTRA_WARNINGS, SAMPLE_TREE, STRICT, c_compiler, fmu_platform
from treegen import tree as tree_mod
from treegen.export.fmu import FMI3, fmi_headers, guid

OK, DISCARD, ERROR = 0, 2, 3
N_FMI3_FUNCTIONS = 75  # every function fmi3Functions.h declares


@pytest.fixture(scope="module")
def built(sample_fmu3, tmp_path_factory):
    """The sample tree's FMI 3.0 FMU (built once per session), unpacked."""
    fmu_platform()
    unzipped = tmp_path_factory.mktemp("fmu3") / "unzipped"
    zipfile.ZipFile(sample_fmu3).extractall(unzipped)
    return {"fmu": sample_fmu3, "dir": unzipped, "tree": tree_mod.load(SAMPLE_TREE)}


def test_members_and_a_plain_c_wrapper(built):
    names = sorted(zipfile.ZipFile(built["fmu"]).namelist())
    assert names == ["binaries/x86_64-linux/treegen_controller.so", "modelDescription.xml", "sources/config.h",
                     "sources/fmi3_slave.c", "sources/treegen_controller.c", "sources/treegen_controller.h"]
    from treegen.resources import templates_dir

    # the wrapper is the same file for every tree: copied verbatim, the model enters through config.h only
    assert (built["dir"] / "sources" / "fmi3_slave.c").read_text() == (templates_dir() / "fmu3" / "fmi3_slave.c").read_text()


def test_fmpy_validates_it(built):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(built["fmu"])) == []


def test_model_description(built):
    tree = built["tree"]
    root = ET.parse(built["dir"] / "modelDescription.xml").getroot()
    assert root.get("fmiVersion") == "3.0" and root.get("instantiationToken") == guid(tree.sha256)
    assert root.find("DefaultExperiment").get("stepSize") == "0.04"
    variables = {v.get("name"): v for v in root.find("ModelVariables")}
    assert all(v.tag == "Float64" for v in variables.values())
    assert {n: v.get("unit") for n, v in variables.items()} == {
        "time": "s", "force": "N", "x": "m", "theta": "rad", "x_dot": "m/s", "theta_dot": "rad/s"}
    assert (variables["force"].get("valueReference"), variables["force"].get("causality")) == ("0", "output")
    assert [variables[n].get("valueReference") for n in tree.inputs] == ["1", "2", "3", "4"]
    assert variables["time"].get("causality") == "independent"
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    assert units == {"m", "rad", "m/s", "rad/s", "N", "s"}
    used = sorted({i for nd in tree.nodes if not nd.is_leaf for i, _ in tree.features[nd.feature].terms})
    assert root.find("ModelStructure/Output").get("dependencies").split() == [str(i + 1) for i in used]


def test_only_the_fmi3_functions_are_exported(built):
    so = built["dir"] / "binaries" / "x86_64-linux" / "treegen_controller.so"
    nm = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True)
    if nm.returncode != 0:
        pytest.skip("nm is not available")
    symbols = [line.split()[-1] for line in nm.stdout.splitlines() if line.split()[-2] in "TtDdBbRr"]
    header = (fmi_headers(FMI3) / "fmi3Functions.h").read_text()
    declared = sorted(set(__import__("re").findall(r"FMI3_Export \w+TYPE\s+(fmi3\w+);", header)))
    assert len(declared) == N_FMI3_FUNCTIONS and sorted(symbols) == declared


def test_the_wrapper_compiles_clean_with_strict_flags(built, tmp_path):
    src = built["dir"] / "sources"
    # the standard header is included as a system header: its own () prototypes are not ours to fix
    cmd = [c_compiler(), *STRICT, *EXTRA_WARNINGS, "-O2", "-fPIC", "-shared",
           f"-I{src}", "-isystem", str(fmi_headers(FMI3)), str(src / "fmi3_slave.c"), str(src / "treegen_controller.c"),
           "-o", str(tmp_path / "strict.so")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_simulate_fmu_on_an_input_table(built):
    from fmpy import simulate_fmu

    tree = built["tree"]
    n = 25
    states = np.random.default_rng(5).normal(size=(n, 4)) * [0.3, 0.05, 0.3, 0.3]
    table = np.zeros(n, dtype=[("time", float)] + [(name, float) for name in tree.inputs])
    table["time"] = np.arange(n) * 0.04
    for k, name in enumerate(tree.inputs):
        table[name] = states[:, k]
    result = simulate_fmu(str(built["fmu"]), start_time=0.0, stop_time=(n - 1) * 0.04, output_interval=0.04,
                          input=table, output=["force"])
    assert len(result) == n
    expected = tree.predict(states)
    assert result["force"][0] == expected[0]
    assert np.array_equal(result["force"][1:], expected[:-1])  # fmpy records the step's start inputs, as for 2.0


def test_fmu3slave_steps_with_no_delay(built):
    from fmpy import read_model_description
    from fmpy.fmi3 import FMU3Slave

    tree = built["tree"]
    md = read_model_description(str(built["fmu"]))
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=str(built["dir"]), modelIdentifier="treegen_controller",
                    instanceName="stepper")
    fmu.instantiate()
    fmu.enterInitializationMode(startTime=0.0)
    assert fmu.getFloat64([0])[0] == tree.predict([[0.0] * 4])[0]  # start values 0
    fmu.exitInitializationMode()
    t = 0.0
    for step, s in enumerate(np.random.default_rng(8).normal(size=(200, 4)) * [0.3, 0.05, 0.3, 0.3]):
        fmu.setFloat64([1, 2, 3, 4], list(s))
        expected = tree.predict([s])[0]
        assert fmu.getFloat64([0])[0] == expected  # right after setFloat64, before any step
        h = [0.04, 0.001, 1.0, 0.0][step % 4]
        event, terminate, early, last = fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        t += h
        assert (event, terminate, early, last) == (False, False, False, t)
        assert fmu.getFloat64([0, 1, 2, 3, 4, 5]) == [expected, *s, t]
    fmu.terminate()
    fmu.freeInstance()


# --- low-level: illegal sequences ----------------------------------------------------------------------------
class Raw3:
    """The FMI 3.0 FMU's shared library through ctypes, with a logMessage callback recording every message."""

    LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)

    def __init__(self, unzipped):
        self.lib = ctypes.CDLL(str(unzipped / "binaries" / "x86_64-linux" / "treegen_controller.so"))
        self.token = ET.parse(unzipped / "modelDescription.xml").getroot().get("instantiationToken").encode()
        self.messages = []
        self._log = self.LOG(lambda env, status, category, message: self.messages.append((status, message.decode())))
        v, p, u, d, b, sz, i = (ctypes.c_void_p, ctypes.c_char_p, ctypes.c_uint, ctypes.c_double, ctypes.c_bool,
                                ctypes.c_size_t, ctypes.c_int)
        sig = {
            "fmi3InstantiateCoSimulation": ([p, p, p, b, b, b, b, v, sz, v, self.LOG, v], v),
            "fmi3InstantiateModelExchange": ([p, p, p, b, b, v, self.LOG], v),
            "fmi3FreeInstance": ([v], None),
            "fmi3EnterInitializationMode": ([v, b, d, d, b, d], i), "fmi3ExitInitializationMode": ([v], i),
            "fmi3Terminate": ([v], i), "fmi3Reset": ([v], i), "fmi3EnterEventMode": ([v], i),
            "fmi3EnterStepMode": ([v], i), "fmi3EnterConfigurationMode": ([v], i),
            "fmi3GetFloat64": ([v, v, sz, v, sz], i), "fmi3SetFloat64": ([v, v, sz, v, sz], i),
            "fmi3GetInt32": ([v, v, sz, v, sz], i), "fmi3SetBoolean": ([v, v, sz, v, sz], i),
            "fmi3DoStep": ([v, d, d, b, v, v, v, v], i), "fmi3GetFMUState": ([v, v], i),
            "fmi3SetTime": ([v, d], i), "fmi3SetDebugLogging": ([v, b, sz, v], i), "fmi3GetVersion": ([], p),
        }
        for name, (args, res) in sig.items():
            fn = getattr(self.lib, name)
            fn.argtypes, fn.restype = args, res

    def instantiate(self, name=b"raw", token=None, event_mode=False, log=True):
        return self.lib.fmi3InstantiateCoSimulation(name, self.token if token is None else token, b"/nowhere/",
                                                    False, False, event_mode, False, None, 0, None,
                                                    self._log if log else self.LOG(), None)

    def ready(self):
        c = self.instantiate()
        assert c
        assert self.lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK
        assert self.lib.fmi3ExitInitializationMode(c) == OK
        return c

    def step(self, c, t, h):
        flags = [ctypes.c_bool() for _ in range(3)]
        last = ctypes.c_double()
        return self.lib.fmi3DoStep(c, t, h, True, *[ctypes.byref(f) for f in flags], ctypes.byref(last))

    def set(self, c, vrs, values):
        n = len(vrs)
        return self.lib.fmi3SetFloat64(c, (ctypes.c_uint * n)(*vrs), n, (ctypes.c_double * n)(*values), n)

    def get(self, c, vrs):
        n = len(vrs)
        out = (ctypes.c_double * n)()
        return self.lib.fmi3GetFloat64(c, (ctypes.c_uint * n)(*vrs), n, out, n), list(out)

    def last_error(self):
        assert self.messages and self.messages[-1][0] == ERROR
        return self.messages[-1][1]


@pytest.fixture()
def raw(built):
    return Raw3(built["dir"])


def test_version(raw):
    assert raw.lib.fmi3GetVersion() == b"3.0"


def test_instantiate_refuses_bad_arguments_without_crashing(raw):
    assert not raw.instantiate(token=b"{00000000-0000-0000-0000-000000000000}")
    assert "wrong instantiationToken" in raw.last_error()
    assert not raw.instantiate(token=None or b"")
    assert not raw.instantiate(name=b"")
    assert "instanceName" in raw.last_error()
    assert not raw.instantiate(event_mode=True)
    assert "Event Mode" in raw.last_error()
    assert not raw.lib.fmi3InstantiateModelExchange(b"me", raw.token, b"/", False, False, None, raw._log)
    assert "Co-Simulation only" in raw.last_error()
    count = len(raw.messages)
    assert not raw.instantiate(token=b"wrong", log=False)  # no logMessage: NULL, no crash
    assert len(raw.messages) == count


def test_calls_on_a_null_instance_return_error(raw):
    assert raw.get(None, [0])[0] == ERROR
    assert raw.step(None, 0.0, 0.04) == ERROR
    assert raw.lib.fmi3EnterInitializationMode(None, False, 0.0, 0.0, False, 0.0) == ERROR
    raw.lib.fmi3FreeInstance(None)


@pytest.mark.parametrize("vr, why", [(0, "is the output force and cannot be set"),
                                     (5, "is the independent variable time"), (6, "is not a value reference"),
                                     (4294967295, "is not a value reference")])
def test_setting_a_non_input_is_an_error_and_changes_nothing(raw, vr, why):
    c = raw.ready()
    assert raw.set(c, [1, vr], [0.5, 1.0]) == ERROR
    assert why in raw.last_error()
    assert raw.get(c, [1])[1] == [0.0]
    raw.lib.fmi3FreeInstance(c)


SEQUENCES = ["get_before_init", "step_before_init", "step_in_initialization", "exit_without_enter", "enter_twice",
             "negative_step", "nan_step", "wrong_time", "terminate_twice", "step_after_terminate",
             "event_mode", "enter_step_mode", "configuration_mode", "fmu_state", "model_exchange_call", "int32",
             "null_vr", "n_values", "null_step_outputs", "bad_log_category"]


@pytest.mark.parametrize("sequence", SEQUENCES)
def test_illegal_sequences_get_fmi3error_and_a_message(raw, sequence):
    lib = raw.lib
    fresh = sequence in ("get_before_init", "step_before_init", "exit_without_enter", "step_in_initialization",
                         "enter_twice")
    c = raw.instantiate() if fresh else raw.ready()
    if sequence == "get_before_init":
        status = raw.get(c, [0])[0]
    elif sequence == "step_before_init":
        status = raw.step(c, 0.0, 0.04)
    elif sequence == "step_in_initialization":
        assert lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK
        status = raw.step(c, 0.0, 0.04)
    elif sequence == "exit_without_enter":
        status = lib.fmi3ExitInitializationMode(c)
    elif sequence == "enter_twice":
        assert lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK
        status = lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0)
    elif sequence == "negative_step":
        status = raw.step(c, 0.0, -0.04)
    elif sequence == "nan_step":
        status = raw.step(c, 0.0, float("nan"))
    elif sequence == "wrong_time":
        assert raw.step(c, 0.0, 0.04) == OK
        status = raw.step(c, 0.08, 0.04)
        assert "currentCommunicationPoint" in raw.last_error()
    elif sequence == "terminate_twice":
        assert lib.fmi3Terminate(c) == OK
        status = lib.fmi3Terminate(c)
    elif sequence == "step_after_terminate":
        assert lib.fmi3Terminate(c) == OK
        status = raw.step(c, 0.0, 0.04)
        assert raw.get(c, [0])[0] == OK  # values can still be read after an error
    elif sequence == "event_mode":
        status = lib.fmi3EnterEventMode(c)
    elif sequence == "enter_step_mode":
        status = lib.fmi3EnterStepMode(c)
    elif sequence == "configuration_mode":
        status = lib.fmi3EnterConfigurationMode(c)
    elif sequence == "fmu_state":
        state = ctypes.c_void_p()
        status = lib.fmi3GetFMUState(c, ctypes.byref(state))
    elif sequence == "model_exchange_call":
        status = lib.fmi3SetTime(c, 0.0)
    elif sequence == "int32":
        assert lib.fmi3GetInt32(c, None, 0, None, 0) == OK  # an empty request is fine
        value = ctypes.c_int()
        status = lib.fmi3GetInt32(c, (ctypes.c_uint * 1)(0), 1, ctypes.byref(value), 1)
    elif sequence == "null_vr":
        status = lib.fmi3GetFloat64(c, None, 1, (ctypes.c_double * 1)(), 1)
    elif sequence == "n_values":
        status = lib.fmi3GetFloat64(c, (ctypes.c_uint * 1)(0), 1, (ctypes.c_double * 2)(), 2)
    elif sequence == "null_step_outputs":
        status = lib.fmi3DoStep(c, 0.0, 0.04, True, None, None, None, None)
    else:
        names = (ctypes.c_char_p * 1)(b"logEverything")
        status = lib.fmi3SetDebugLogging(c, True, 1, names)
    assert status == ERROR
    assert raw.last_error().startswith("fmi3")
    # after an error the instance is in the error state: stepping is refused, reset brings it back
    assert raw.step(c, 0.0, 0.04) == ERROR
    assert lib.fmi3Reset(c) == OK
    assert lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK
    assert lib.fmi3ExitInitializationMode(c) == OK
    assert raw.step(c, 0.0, 0.04) == OK
    lib.fmi3FreeInstance(c)


def test_instances_in_one_process_are_independent(raw, built):
    tree = built["tree"]
    a, b = raw.ready(), raw.ready()
    sa, sb = [0.1, 0.08, 0.2, 0.5], [-0.1, -0.08, -0.2, -0.5]
    assert raw.set(a, [1, 2, 3, 4], sa) == OK and raw.set(b, [1, 2, 3, 4], sb) == OK
    assert raw.get(a, [0])[1][0] == tree.predict([sa])[0]
    assert raw.get(b, [0])[1][0] == tree.predict([sb])[0]
    assert raw.lib.fmi3Terminate(a) == OK and raw.get(a, [0])[1][0] == tree.predict([sa])[0]
    raw.lib.fmi3FreeInstance(a)
    assert raw.step(b, 0.0, 0.04) == OK
    raw.lib.fmi3FreeInstance(b)


def test_nan_and_inf_inputs_get_the_tree_answer(raw, built):
    tree = built["tree"]
    c = raw.ready()
    for s in ([np.nan] * 4, [np.inf, -np.inf, np.nan, 1.0], [0.0, np.inf, 0.0, -np.inf], [1e39, -1e39, 0.0, 0.0]):
        assert raw.set(c, [1, 2, 3, 4], s) == OK
        assert raw.get(c, [0])[1][0] == tree.predict([s])[0]
    raw.lib.fmi3FreeInstance(c)
