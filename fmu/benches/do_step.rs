//! The FMU's `fmi2DoStep` against the native twin step (issue 17: no more than 10 % over it).
//!
//! `cargo bench -p evdp_fmu --bench do_step`. Three loops of one twin step each, on the
//! evdp37kw preset at full load (18 deg, 28 MPa, 7000 rpm):
//! * `native_step`: `Evdp::step_into` (what `evdp simulate` runs each step);
//! * `fmi2DoStep`: the C entry point with h = dt (inputs held);
//! * `fmi2_set_step_get`: a co-simulation master's whole exchange per step: fmi2SetReal of the
//!   5 inputs, fmi2DoStep, fmi2GetReal of the 39 outputs.
//!
//! The FMU instance is made through `fmi2Instantiate` on a resources folder holding the same
//! configuration text as `evdp fmu export --preset evdp37kw`.

use criterion::{criterion_group, criterion_main, Criterion};
use evdp_fmu::fmi2::*;
use evdp_fmu::vars::{INPUT_VR0, N_OUTPUTS, OUTPUT_VR0};
use std::ffi::CString;
use std::hint::black_box;
use twin::model::{Evdp, Inputs, Outputs};

const CONFIG: &str = "preset = \"evdp37kw\"\n";

fn inputs() -> Inputs {
    Inputs {
        angle_cmd_rad: 18f64.to_radians(),
        shaft_speed_rad_s: 7000.0 * std::f64::consts::PI / 30.0,
        load_pressure_pa: 28e6,
        boost_pressure_pa: 0.5e6,
        ambient_k: 343.15,
        hold_temperatures: false,
    }
}

struct Fmu {
    c: fmi2Component,
    _cb: Box<fmi2CallbackFunctions>,
    dir: std::path::PathBuf,
}

fn instantiate() -> Fmu {
    let dir = std::env::temp_dir().join(format!("evdp-fmu-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(evdp_fmu::CONFIG_RESOURCE), CONFIG).unwrap();
    let uri = CString::new(format!("file://{}", dir.display())).unwrap();
    let guid = CString::new(evdp_fmu::guid_of(CONFIG)).unwrap();
    let cb = Box::new(fmi2CallbackFunctions {
        logger: None,
        allocateMemory: None,
        freeMemory: None,
        stepFinished: None,
        componentEnvironment: std::ptr::null_mut(),
    });
    let c = unsafe {
        fmi2Instantiate(
            c"bench".as_ptr(),
            fmi2CoSimulation,
            guid.as_ptr(),
            uri.as_ptr(),
            &*cb,
            0,
            0,
        )
    };
    assert!(!c.is_null());
    let i = inputs();
    let vr: Vec<u32> = (0..5).map(|k| INPUT_VR0 + k).collect();
    let v = [
        i.angle_cmd_rad,
        i.shaft_speed_rad_s,
        i.load_pressure_pa,
        i.boost_pressure_pa,
        i.ambient_k,
    ];
    unsafe {
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(c), fmi2OK);
        assert_eq!(fmi2SetReal(c, vr.as_ptr(), 5, v.as_ptr()), fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(c), fmi2OK);
    }
    Fmu { c, _cb: cb, dir }
}

fn bench(cr: &mut Criterion) {
    let cfg = twin::params::Config::preset("evdp37kw").unwrap();
    let mp = twin::params::estimate(&cfg).unwrap();
    let model = Evdp::new(&mp).unwrap();
    let dt = model.dt;
    let inp = inputs();
    let mut g = cr.benchmark_group("one twin step");

    let mut st = model.initial_state(&inp, 343.15);
    let mut out = Outputs::default();
    g.bench_function("native_step", |b| {
        b.iter(|| {
            model.step_into(black_box(&inp), &mut st, &mut out).unwrap();
            black_box(&out);
        })
    });

    // the same on heap-held state and outputs (where an FMU instance keeps them)
    struct Held {
        model: Evdp,
        st: twin::model::State,
        out: Outputs,
    }
    let mut h = Box::new(Held {
        model: Evdp::new(&mp).unwrap(),
        st: model.initial_state(&inp, 293.15),
        out: Outputs::default(),
    });
    g.bench_function("native_step_boxed", |b| {
        b.iter(|| {
            let h = &mut *h;
            h.model
                .step_into(black_box(&inp), &mut h.st, &mut h.out)
                .unwrap();
            black_box(&h.out);
        })
    });

    // the safe instance under the C layer
    let mut inst = evdp_fmu::instance::Instance::new(CONFIG, "bench").unwrap();
    for (j, v) in [
        inp.angle_cmd_rad,
        inp.shaft_speed_rad_s,
        inp.load_pressure_pa,
        inp.boost_pressure_pa,
        inp.ambient_k,
    ]
    .iter()
    .enumerate()
    {
        inst.set_real(INPUT_VR0 + j as u32, *v).unwrap();
    }
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    let (mut t, mut k) = (0.0, 0u64);
    g.bench_function("Instance::do_step", |b| {
        b.iter(|| {
            inst.do_step(t, dt).unwrap();
            k += 1;
            t = k as f64 * dt;
        })
    });

    let f = instantiate();
    let mut t = 0.0;
    let mut k: u64 = 0;
    g.bench_function("fmi2DoStep", |b| {
        b.iter(|| {
            let s = unsafe { fmi2DoStep(f.c, t, dt, 1) };
            debug_assert_eq!(s, fmi2OK);
            k += 1;
            t = k as f64 * dt;
            black_box(s);
        })
    });
    unsafe { fmi2FreeInstance(f.c) };

    let f = instantiate();
    let (mut t, mut k) = (0.0, 0u64);
    let in_vr: Vec<u32> = (0..5).map(|j| INPUT_VR0 + j).collect();
    let out_vr: Vec<u32> = (0..N_OUTPUTS as u32).map(|j| OUTPUT_VR0 + j).collect();
    let in_v = [
        inp.angle_cmd_rad,
        inp.shaft_speed_rad_s,
        inp.load_pressure_pa,
        inp.boost_pressure_pa,
        inp.ambient_k,
    ];
    let mut out_v = vec![0.0; N_OUTPUTS];
    g.bench_function("fmi2_set_step_get", |b| {
        b.iter(|| unsafe {
            fmi2SetReal(f.c, in_vr.as_ptr(), 5, black_box(in_v.as_ptr()));
            let s = fmi2DoStep(f.c, t, dt, 1);
            fmi2GetReal(f.c, out_vr.as_ptr(), N_OUTPUTS, out_v.as_mut_ptr());
            k += 1;
            t = k as f64 * dt;
            black_box((s, &out_v));
        })
    });
    unsafe { fmi2FreeInstance(f.c) };
    let _ = std::fs::remove_dir_all(&f.dir);
    g.finish();
}

/// Interleaved rounds of 20 000 steps each, native and fmi2DoStep alternating, on a shared
/// (loaded) machine: the minimum per-step time of each over the rounds, and their ratio.
fn ratio(_: &mut Criterion) {
    let cfg = twin::params::Config::preset("evdp37kw").unwrap();
    let mp = twin::params::estimate(&cfg).unwrap();
    let model = Evdp::new(&mp).unwrap();
    let dt = model.dt;
    let inp = inputs();
    let mut st = model.initial_state(&inp, 293.15);
    let mut out = Outputs::default();
    let f = instantiate();
    let (mut t, mut k) = (0.0, 0u64);
    const N: u32 = 20_000;
    let (mut best_native, mut best_fmu) = (f64::INFINITY, f64::INFINITY);
    let mut ratios = Vec::new();
    for _ in 0..40 {
        let t0 = std::time::Instant::now();
        for _ in 0..N {
            model.step_into(black_box(&inp), &mut st, &mut out).unwrap();
            black_box(&out);
        }
        let native = t0.elapsed().as_secs_f64() / N as f64;
        let t0 = std::time::Instant::now();
        for _ in 0..N {
            let s = unsafe { fmi2DoStep(f.c, t, dt, 1) };
            k += 1;
            t = k as f64 * dt;
            black_box(s);
        }
        let fmu = t0.elapsed().as_secs_f64() / N as f64;
        best_native = best_native.min(native);
        best_fmu = best_fmu.min(fmu);
        ratios.push(fmu / native);
    }
    unsafe { fmi2FreeInstance(f.c) };
    let _ = std::fs::remove_dir_all(&f.dir);
    ratios.sort_by(|a, b| a.total_cmp(b));
    println!(
        "interleaved 40 x {N} steps: native min {:.1} ns, fmi2DoStep min {:.1} ns, ratio of minima {:.3}, median ratio {:.3}",
        best_native * 1e9,
        best_fmu * 1e9,
        best_fmu / best_native,
        ratios[ratios.len() / 2]
    );
}

criterion_group!(benches, bench, ratio);
criterion_main!(benches);
