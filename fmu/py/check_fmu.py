#!/usr/bin/env python3
"""Independent importers of the evdp FMU (tests/fmu.rs runs this).

    check_fmu.py compare FMU INPUTS.csv SIM.csv   FMPy validate_fmu + simulate_fmu vs evdp simulate
    check_fmu.py state FMU                        save, run, restore, rerun (FMPy FMU2Slave)
    check_fmu.py instances FMU                    two instances in one process stay independent
    check_fmu.py errors FMU                       FMI errors go to the logger and the status
    check_fmu.py libcosim FMU                     a second importer (libcosimpy, OSP libcosim)

Prints one JSON object on success. Exit 3 when a Python module is missing (the Rust test then
skips, or fails under EVDP_REQUIRE_PYTHON=1), 1 on a failed check.
"""
import ctypes
import json
import math
import shutil
import sys
import tempfile

try:
    import numpy as np
    import fmpy
    from fmpy import read_model_description, extract
    from fmpy import calloc, free
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (FMU2Slave, fmi2OK, fmi2Error, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE,
                           fmi2CallbackFreeMemoryTYPE)
    from fmpy.logging import addLoggerProxy
    from fmpy.validation import validate_fmu
except ImportError as e:  # pragma: no cover
    print(f"missing python module: {e}", file=sys.stderr)
    sys.exit(3)

# TwinPrediction field -> column of `evdp simulate --csv`
CSV_OF = {
    "swash_angle_cmd": "angle_cmd_rad", "swash_angle": "angle_rad",
    "shaft_speed": "shaft_speed_rad_s", "shaft_torque": "shaft_torque_nm",
    "pressure_a": "p_a_pa", "pressure_b": "p_b_pa", "flow_a": "flow_a_m3_s",
    "flow_b": "flow_b_m3_s", "servo_current": "current_a",
    "servo_speed": "motor_speed_rad_s", "case_temperature": "t_drain_k",
    "servo_voltage": "voltage_v", "pressure_drain": "p_drain_pa",
    "pressure_transmission": "p_transmission_pa", "pressure_motor_volume": "p_motor_volume_pa",
    "flow_ideal": "flow_ideal_m3_s", "flow_leak": "flow_leak_m3_s",
    "temperature_port_a": "t_port_a_k", "temperature_port_b": "t_port_b_k",
    "temperature_drain": "t_drain_k", "temperature_transmission": "t_transmission_k",
    "temperature_motor_volume": "t_motor_volume_k", "temperature_heat_sink": "t_heat_sink_k",
    "temperature_winding": "t_winding_k", "temperature_motor_shell": "t_motor_shell_k",
    "temperature_pump_housing": "t_pump_housing_k", "power_shaft": "power_shaft_w",
    "power_electric": "power_electric_w", "power_hydraulic": "power_hydraulic_w",
    "loss_copper": "loss_copper_w", "loss_rotor": "loss_rotor_w",
    "loss_volumetric": "loss_volumetric_w", "loss_mechanical": "loss_mechanical_w",
    "loss_gear": "loss_gear_w", "loss_screw": "loss_screw_w", "loss_swash": "loss_swash_w",
    "efficiency_total": "efficiency_total", "screw_force": "screw_force_n",
    "load_moment": "load_moment_nm",
}
INPUTS = ["angle_cmd_rad", "shaft_speed_rad_s", "load_pressure_pa", "boost_pressure_pa",
          "ambient_temperature_k"]


def callbacks(logger):
    """FMI callbacks whose logger calls logger(status, message) (the message formatted by
    FMPy's variadic proxy)."""
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(
        lambda env, inst, status, cat, msg: logger(status, msg.decode()))
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(cb))
    return cb


def fail(msg, **extra):
    print(json.dumps({"ok": False, "error": msg, **extra}))
    sys.exit(1)


def rel_err(a, b):
    if math.isnan(a) and math.isnan(b):
        return 0.0
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def cmd_compare(fmu, inputs_csv, sim_csv):
    problems = validate_fmu(fmu)
    if problems:
        fail("validate_fmu", problems=[str(p) for p in problems])
    md = read_model_description(fmu)
    dt = float(md.defaultExperiment.stepSize)
    with open(inputs_csv) as f:
        meta = json.loads(f.readline().lstrip("#"))
    inp = np.genfromtxt(inputs_csv, delimiter=",", names=True, skip_header=1)
    n = len(inp)
    sim = np.genfromtxt(sim_csv, delimiter=",", names=True)
    if len(sim) != n:
        fail(f"simulate CSV has {len(sim)} rows, the inputs {n}")
    res = fmpy.simulate_fmu(
        fmu, stop_time=n * dt, output_interval=dt, input=inp,
        start_values={"initial_temperature_k": meta["initial_temperature_k"],
                      "hold_temperatures": meta["hold_temperatures"]},
        output=list(CSV_OF), validate=True)
    if len(res) != n + 1:
        fail(f"FMPy returned {len(res)} rows, expected {n + 1}")
    worst = (0.0, None, None)
    for k in range(n):
        row = res[k + 1]   # FMPy's row 0 is the initial point; CSV row k ends step k
        t_sim = sim["t_s"][k]
        if rel_err(row["time"], t_sim) > 1e-12:
            fail(f"output instant {k}: FMPy t = {row['time']!r}, simulate t = {t_sim!r}")
        for name, col in CSV_OF.items():
            e = rel_err(float(row[name]), float(sim[col][k]))
            if e > worst[0]:
                worst = (e, name, float(t_sim))
    if worst[0] > 1e-9:
        fail("outputs differ beyond 1e-9 relative", max_rel_err=worst[0], field=worst[1],
             t_s=worst[2])
    print(json.dumps({"ok": True, "problems": 0, "instants": n, "fields": len(CSV_OF),
                      "max_rel_err": worst[0], "worst_field": worst[1], "step_s": dt}))


class Slave:
    """An instance through FMPy's FMU2Slave with a logger that keeps the messages."""

    def __init__(self, unzipped, md, name):
        self.messages = []
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.cb = callbacks(lambda status, msg: self.messages.append((status, msg)))
        self.fmu.instantiate(loggingOn=False, callbacks=self.cb)

    def init(self, inputs, params=None):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for k, v in (params or {}).items():
            self.fmu.setReal([self.vr[k]], [v])
        self.set_inputs(inputs)
        self.fmu.exitInitializationMode()

    def set_inputs(self, inputs):
        self.fmu.setReal([self.vr[k] for k in INPUTS], list(inputs))

    def outputs(self):
        vrs = [self.vr[n] for n in CSV_OF]
        return self.fmu.getReal(vrs)


def duty_inputs(k):
    """A varying input sequence: a square wave on the angle and a load ramp."""
    angle = 0.30 if (k // 200) % 2 == 0 else 0.18
    return [angle, 733.0, 28e6 - 2e3 * k, 0.5e6, 343.15]


def run(slave, t0, n, dt, start_k=0):
    out = []
    for j in range(n):
        slave.set_inputs(duty_inputs(start_k + j))
        slave.fmu.doStep(currentCommunicationPoint=t0 + j * dt, communicationStepSize=dt)
        out.append(slave.outputs())
    return out


def same(a, b):
    return all(x == y or (math.isnan(x) and math.isnan(y))
               for ra, rb in zip(a, b) for x, y in zip(ra, rb)) and len(a) == len(b)


def cmd_state(fmu):
    md = read_model_description(fmu)
    dt = float(md.defaultExperiment.stepSize)
    d = extract(fmu)
    try:
        s = Slave(d, md, "state")
        s.init(duty_inputs(0), {"initial_temperature_k": 343.15})
        run(s, 0.0, 300, dt)
        t1 = 300 * dt
        st = s.fmu.getFMUstate()
        blob = s.fmu.serializeFMUstate(st)
        a = run(s, t1, 500, dt, 300)
        # restore (in memory), rerun
        s.fmu.setFMUstate(st)
        b = run(s, t1, 500, dt, 300)
        # restore from the serialised bytes, rerun
        st2 = s.fmu.deSerializeFMUstate(blob)
        s.fmu.setFMUstate(st2)
        c = run(s, t1, 500, dt, 300)
        s.fmu.freeFMUstate(st)
        s.fmu.freeFMUstate(st2)
        if not same(a, b):
            fail("get/set FMU state: the rerun differs")
        if not same(a, c):
            fail("serialised FMU state: the rerun differs")
        if same(a[:1], [run_first_of_fresh(d, md, dt)]):
            fail("the rerun equals a fresh start: the state did not matter (test cannot fail)")
        s.fmu.terminate()
        s.fmu.freeInstance()
    finally:
        shutil.rmtree(d, ignore_errors=True)
    print(json.dumps({"ok": True, "steps_rerun": 500, "serialized_bytes": len(blob)}))


def run_first_of_fresh(d, md, dt):
    s = Slave(d, md, "fresh")
    s.init(duty_inputs(300), {"initial_temperature_k": 343.15})
    r = run(s, 0.0, 1, dt, 300)[0]
    s.fmu.terminate()
    s.fmu.freeInstance()
    return r


def cmd_instances(fmu):
    md = read_model_description(fmu)
    dt = float(md.defaultExperiment.stepSize)
    d = extract(fmu)
    try:
        # A alone
        a = Slave(d, md, "alone")
        a.init(duty_inputs(0))
        ref = run(a, 0.0, 400, dt)
        a.fmu.terminate()
        a.fmu.freeInstance()
        # A and B interleaved in one process (the same shared library), B on other inputs
        # and another parameter set
        a = Slave(d, md, "a")
        b = Slave(d, md, "b")
        a.init(duty_inputs(0))
        b.init([0.05, 500.0, 5e6, 0.4e6, 300.0],
               {"initial_temperature_k": 300.0, "active.gear_ratio": 1.5})
        got, other = [], []
        for j in range(400):
            a.set_inputs(duty_inputs(j))
            b.set_inputs([0.05 + 1e-4 * j, 500.0, 5e6, 0.4e6, 300.0])
            b.fmu.doStep(currentCommunicationPoint=j * dt, communicationStepSize=dt)
            a.fmu.doStep(currentCommunicationPoint=j * dt, communicationStepSize=dt)
            got.append(a.outputs())
            other.append(b.outputs())
        if not same(ref, got):
            fail("instance A's outputs changed when B ran beside it")
        if same(got, other):
            fail("A and B gave the same outputs (B did not run on its own inputs)")
        for x in (a, b):
            x.fmu.terminate()
            x.fmu.freeInstance()
    finally:
        shutil.rmtree(d, ignore_errors=True)
    print(json.dumps({"ok": True, "steps": 400}))


def cmd_errors(fmu):
    md = read_model_description(fmu)
    dt = float(md.defaultExperiment.stepSize)
    d = extract(fmu)
    checks = {}
    try:
        s = Slave(d, md, "err")
        f = s.fmu
        lib_get_real = f.dll.fmi2GetReal

        def status_of(fn, *args):
            try:
                fn(*args)
                return fmi2OK
            except FMICallException as e:
                return e.status

        # doStep before initialisation
        checks["doStep_before_init"] = status_of(f.doStep, 0.0, dt)
        # a bad parameter value: validated at initialisation, the message of `evdp params`
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.setReal([s.vr["active.gear_ratio"]], [0.5])
        checks["bad_parameter"] = status_of(f.exitInitializationMode)
        checks["bad_parameter_message"] = any("gear_ratio" in m and ">= 1" in m
                                              for _, m in s.messages)
        f.setReal([s.vr["active.gear_ratio"]], [1.0])
        f.setReal([s.vr["initial_temperature_k"]], [343.15])
        checks["fixed_ok"] = status_of(f.exitInitializationMode)
        # a non-multiple step: error, state unchanged
        n0 = len(s.messages)
        checks["non_multiple_step"] = status_of(f.doStep, 0.0, 1.5 * dt)
        checks["non_multiple_message"] = any("whole multiple" in m for _, m in s.messages[n0:])
        checks["step_after_error"] = status_of(f.doStep, 0.0, 10 * dt)
        # a bad value reference
        checks["bad_vr"] = status_of(f.getReal, [99999])
        # setting a parameter after initialisation
        checks["param_after_init"] = status_of(f.setReal, [s.vr["active.gear_ratio"]], [2.0])
        # a null value array with nvr > 0, called through ctypes (FMPy would raise first)
        vr = (ctypes.c_uint * 1)(s.vr["swash_angle"])
        lib_get_real.restype = ctypes.c_int
        lib_get_real.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t,
                                 ctypes.c_void_p]
        checks["null_value"] = lib_get_real(f.component, vr, 1, None)
        checks["null_vr"] = lib_get_real(f.component, None, 1, None)
        # a null component
        checks["null_component"] = lib_get_real(None, vr, 1, None)
        # a non-finite input
        checks["nan_input"] = status_of(f.setReal, [s.vr["angle_cmd_rad"]], [float("nan")])
        # a serialised state that is not one
        bad = (ctypes.c_char * 4)(*b"junk")
        st = ctypes.c_void_p()
        f.dll.fmi2DeSerializeFMUstate.restype = ctypes.c_int
        f.dll.fmi2DeSerializeFMUstate.argtypes = [ctypes.c_void_p, ctypes.c_void_p,
                                                  ctypes.c_size_t, ctypes.c_void_p]
        checks["bad_serialized_state"] = f.dll.fmi2DeSerializeFMUstate(
            f.component, bad, 4, ctypes.byref(st))
        checks["still_steps"] = status_of(f.doStep, 10 * dt, dt)
        f.terminate()
        f.freeInstance()
        # a wrong GUID at instantiation: no instance, a logged message
        msgs = []
        g = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=d,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="guid")
        try:
            cb = callbacks(lambda status, msg: msgs.append(msg))
            g.instantiate(callbacks=cb)
            checks["wrong_guid_instantiated"] = True
        except Exception:
            checks["wrong_guid_instantiated"] = False
        checks["wrong_guid_message"] = any("GUID" in m or "fmuGUID" in m for m in msgs)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    want = {
        "doStep_before_init": fmi2Error, "bad_parameter": fmi2Error,
        "bad_parameter_message": True, "fixed_ok": fmi2OK, "non_multiple_step": fmi2Error,
        "non_multiple_message": True, "step_after_error": fmi2OK, "bad_vr": fmi2Error,
        "param_after_init": fmi2Error, "null_value": fmi2Error, "null_vr": fmi2Error,
        "null_component": fmi2Error, "nan_input": fmi2Error, "bad_serialized_state": fmi2Error,
        "still_steps": fmi2OK, "wrong_guid_instantiated": False, "wrong_guid_message": True,
    }
    bad = {k: (checks.get(k), v) for k, v in want.items() if checks.get(k) != v}
    if bad:
        fail("FMI error handling", got_vs_want=bad, messages=[m for _, m in s.messages])
    print(json.dumps({"ok": True, "checks": len(want),
                      "messages": [m for _, m in s.messages]}))


def cmd_libcosim(fmu):
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimSlave import CosimLocalSlave
        from libcosimpy.CosimManipulator import CosimManipulator
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        log_output_level(CosimLogLevel.WARNING)
    except ImportError as e:
        print(f"missing python module: {e}", file=sys.stderr)
        sys.exit(3)
    md = read_model_description(fmu)
    dt = float(md.defaultExperiment.stepSize)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    n = 500
    inputs = [0.30, 733.0, 20e6, 0.5e6, 343.15]
    ex = CosimExecution.from_step_size(step_size=round(dt * 1e9))
    slave = CosimLocalSlave(fmu_path=fmu, instance_name="evdp")
    idx = ex.add_local_slave(local_slave=slave)
    if idx < 0:
        fail("libcosim could not load the FMU")
    for name, v in zip(INPUTS, inputs):
        ex.real_initial_value(slave_index=idx, variable_reference=vr[name], value=v)
    ex.real_initial_value(slave_index=idx, variable_reference=vr["initial_temperature_k"],
                          value=343.15)
    obs = CosimObserver.create_last_value()
    ex.add_observer(observer=obs)
    if not ex.step(step_count=n):
        fail("libcosim: the steps failed")
    names = list(CSV_OF)
    got = obs.last_real_values(slave_index=idx, variable_references=[vr[k] for k in names])
    # the same run through FMPy
    res = fmpy.simulate_fmu(fmu, stop_time=n * dt, output_interval=dt,
                            start_values=dict(zip(INPUTS, inputs),
                                              initial_temperature_k=343.15),
                            output=names)
    want = [float(res[-1][k]) for k in names]
    worst = max(rel_err(a, b) for a, b in zip(got, want))
    if worst > 1e-9:
        fail("libcosim and FMPy disagree", max_rel_err=worst,
             got=dict(zip(names, got)), want=dict(zip(names, want)))
    print(json.dumps({"ok": True, "steps": n, "max_rel_err_vs_fmpy": worst,
                      "swash_angle": got[names.index("swash_angle")]}))


def main():
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    cmd, args = sys.argv[1], sys.argv[2:]
    {"compare": cmd_compare, "state": cmd_state, "instances": cmd_instances,
     "errors": cmd_errors, "libcosim": cmd_libcosim}[cmd](*args)


if __name__ == "__main__":
    main()
