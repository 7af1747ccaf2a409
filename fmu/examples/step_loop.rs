//! N twin steps, natively or through `fmi2DoStep`, for a load-independent cost comparison
//! with hardware counters (BENCHMARKS.md):
//! `perf stat -e instructions:u,cycles:u target/release/examples/step_loop native|fmu N`.

use evdp_fmu::fmi2::*;
use std::ffi::CString;
use std::hint::black_box;
use twin::model::{Evdp, Inputs, Outputs};

const CONFIG: &str = "preset = \"evdp37kw\"\n";

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map(String::as_str).unwrap_or("native");
    let n: u64 = args
        .get(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let inp = Inputs {
        angle_cmd_rad: 18f64.to_radians(),
        shaft_speed_rad_s: 7000.0 * std::f64::consts::PI / 30.0,
        load_pressure_pa: 28e6,
        boost_pressure_pa: 0.5e6,
        ambient_k: 343.15,
        hold_temperatures: false,
    };
    let cfg = twin::params::Config::preset("evdp37kw").expect("preset");
    let mp = twin::params::estimate(&cfg).expect("params");
    let model = Evdp::new(&mp).expect("model");
    let dt = model.dt;
    match mode {
        "native" => {
            let mut st = model.initial_state(&inp, 293.15);
            let mut out = Outputs::default();
            for _ in 0..n {
                model
                    .step_into(black_box(&inp), &mut st, &mut out)
                    .expect("step");
                black_box(&out);
            }
            println!("native: {n} steps, t = {} s", st.t_s);
        }
        "fmu" => {
            let dir = std::env::temp_dir().join(format!("evdp-fmu-loop-{}", std::process::id()));
            std::fs::create_dir_all(&dir).expect("dir");
            std::fs::write(dir.join(evdp_fmu::CONFIG_RESOURCE), CONFIG).expect("config");
            let uri = CString::new(format!("file://{}", dir.display())).expect("uri");
            let guid = CString::new(evdp_fmu::guid_of(CONFIG)).expect("guid");
            let cb = fmi2CallbackFunctions {
                logger: None,
                allocateMemory: None,
                freeMemory: None,
                stepFinished: None,
                componentEnvironment: std::ptr::null_mut(),
            };
            let vr: Vec<u32> = (0..5).collect();
            let v = [
                inp.angle_cmd_rad,
                inp.shaft_speed_rad_s,
                inp.load_pressure_pa,
                inp.boost_pressure_pa,
                inp.ambient_k,
            ];
            unsafe {
                let c = fmi2Instantiate(
                    c"loop".as_ptr(),
                    fmi2CoSimulation,
                    guid.as_ptr(),
                    uri.as_ptr(),
                    &cb,
                    0,
                    0,
                );
                assert!(!c.is_null());
                fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0);
                fmi2EnterInitializationMode(c);
                fmi2SetReal(c, vr.as_ptr(), 5, v.as_ptr());
                assert_eq!(fmi2ExitInitializationMode(c), fmi2OK);
                for k in 0..n {
                    let s = fmi2DoStep(c, k as f64 * dt, dt, 1);
                    assert_eq!(s, fmi2OK);
                }
                fmi2FreeInstance(c);
            }
            let _ = std::fs::remove_dir_all(&dir);
            println!("fmu: {n} steps");
        }
        _ => eprintln!("usage: step_loop native|fmu [N]"),
    }
}
