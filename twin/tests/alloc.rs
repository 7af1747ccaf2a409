//! `Evdp::step` must not allocate: a counting global allocator proves it.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_and_duty_sampling_allocate_nothing() {
    use twin::duty::DutyCycle;
    use twin::model::Evdp;
    use twin::params::{estimate, Config, LoadMomentModel, MotorModel};
    for (motor, moment) in [
        (MotorModel::Dc, LoadMomentModel::Averaged),
        (MotorModel::Dq, LoadMomentModel::PerPiston),
    ] {
        let mut cfg = Config::preset("evdp37kw").expect("preset");
        cfg.options.motor_model = motor;
        cfg.options.load_moment = moment;
        let p = estimate(&cfg).expect("estimate");
        let m = Evdp::new(&p).expect("model");
        let duty = DutyCycle::builtin("evdp37kw-reference").expect("duty");
        let mut st = m.initial_state(&twin::sim::inputs_at(&duty, 0.0), 343.15);
        // warm up (nothing lazy should remain), then count
        for k in 0..1000 {
            m.step(&twin::sim::inputs_at(&duty, k as f64 * m.dt), &mut st)
                .expect("step");
        }
        let before = ALLOCS.load(Ordering::SeqCst);
        let mut sink = 0.0;
        for k in 1000..201_000 {
            // 20 s of the reference duty: every segment, thermal updates included
            let o = m
                .step(&twin::sim::inputs_at(&duty, k as f64 * m.dt), &mut st)
                .expect("step");
            sink += o.angle_rad;
        }
        let after = ALLOCS.load(Ordering::SeqCst);
        assert!(sink.is_finite());
        assert_eq!(
            after - before,
            0,
            "{motor:?}/{moment:?}: {} allocations in 200000 steps",
            after - before
        );
        // the counter itself works
        let v: Vec<u8> = Vec::with_capacity(16);
        assert!(ALLOCS.load(Ordering::SeqCst) > after);
        drop(v);
    }
}
