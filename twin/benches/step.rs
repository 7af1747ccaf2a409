//! Criterion benches: one model step, and whole duty-cycle runs (real-time factor =
//! simulated seconds / wall seconds; see BENCHMARKS.md).
use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use twin::duty::DutyCycle;
use twin::model::Evdp;
use twin::params::{estimate, Config};
use twin::sim::{inputs_at, simulate, RunOptions};

fn bench(c: &mut Criterion) {
    for preset in ["evdp37kw", "prototype"] {
        let p = estimate(&Config::preset(preset).expect("preset")).expect("estimate");
        let m = Evdp::new(&p).expect("model");
        let duty = DutyCycle::builtin("evdp37kw-reference").expect("duty");
        let inp = inputs_at(&duty, 1.0);
        let mut st = m.initial_state(&inp, 343.15);
        let mut g = c.benchmark_group(format!("step/{preset}"));
        g.throughput(Throughput::Elements(1));
        g.bench_function("one_step_full_load", |b| {
            b.iter(|| black_box(m.step(black_box(&inp), &mut st).expect("step")))
        });
        // what replay and live take between two rig samples (no outputs)
        g.bench_function("one_advance_full_load", |b| {
            b.iter(|| m.advance(black_box(&inp), &mut st).expect("advance"))
        });
        g.finish();
    }
    let p = estimate(&Config::preset("evdp37kw").expect("preset")).expect("estimate");
    let m = Evdp::new(&p).expect("model");
    let mut g = c.benchmark_group("duty/evdp37kw");
    g.sample_size(10);
    let duty = DutyCycle::builtin("evdp37kw-reference").expect("duty");
    g.throughput(Throughput::Elements(100_000));
    g.bench_function("reference_one_cycle_10s_step_loop", |b| {
        b.iter(|| {
            let mut st = m.initial_state(&inputs_at(&duty, 0.0), 343.15);
            for k in 0..100_000u64 {
                black_box(
                    m.step(&inputs_at(&duty, k as f64 * m.dt), &mut st)
                        .expect("step"),
                );
            }
        })
    });
    g.bench_function("reference_one_cycle_10s_simulate", |b| {
        b.iter(|| {
            let opts = RunOptions {
                max_time_s: Some(10.0),
                probe_bandwidth: false,
                ..Default::default()
            };
            black_box(simulate(&m, &p, &duty, opts, &mut |_| {}, &mut |_, _| true).expect("run"))
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
