//! Counting global allocator: `Controller::step` and `closure_test` allocate nothing.

use caging_core::*;
use glam::DVec2;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static BYTES: AtomicUsize = AtomicUsize::new(0);
static CALLS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the measuring thread counts: libtest's own threads (its "running for over 60
    // seconds" notice on a loaded machine, say) allocate too.
    static MEASURING: Cell<bool> = const { Cell::new(false) };
}

fn count(bytes: usize) {
    if MEASURING.with(Cell::get) {
        BYTES.fetch_add(bytes, Ordering::SeqCst);
        CALLS.fetch_add(1, Ordering::SeqCst);
    }
}

// SAFETY: delegates to the system allocator, only counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count(l.size());
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count(n);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn measure<F: FnMut()>(mut f: F) -> (usize, usize) {
    let (b0, c0) = (BYTES.load(Ordering::SeqCst), CALLS.load(Ordering::SeqCst));
    MEASURING.with(|m| m.set(true));
    f();
    MEASURING.with(|m| m.set(false));
    (
        BYTES.load(Ordering::SeqCst) - b0,
        CALLS.load(Ordering::SeqCst) - c0,
    )
}

#[test]
fn step_and_closure_test_do_not_allocate() {
    let object = ConvexPolygon::regular(7, 0.5).unwrap();
    let shapes = [
        RobotShape::Point,
        RobotShape::Disc { radius: 0.1 },
        RobotShape::Polygon(ConvexPolygon::rectangle(0.2, 0.12).unwrap()),
    ];
    let n = 6;
    for shape in shapes {
        for kin in [Kinematics::Holonomic, Kinematics::DifferentialDrive] {
            let cfg = ControllerConfig {
                goal: DVec2::new(3.0, 0.0),
                ..Default::default()
            };
            let mut ctl = Controller::new(cfg, &object, shape.clone(), kin).unwrap();
            let mut input = ControlInput {
                own_index: 2,
                object: ObjectEstimate {
                    position: DVec2::ZERO,
                    theta: 0.1,
                    delta: 0.05,
                },
                inputs_valid: true,
                team_closed: true,
                ..Default::default()
            };
            let geo = CageGeometry::new(&object, shape.clone()).unwrap();
            let mut poses = [Pose::default(); 6];
            for (k, p) in poses.iter_mut().enumerate() {
                *p = Pose::new(DVec2::from_angle(k as f64 * 1.047) * 0.62, 0.3 * k as f64);
                input.teammates[k] = *p;
                input.valid[k] = true;
            }
            input.own = poses[2];
            // Warm up (first use of any lazily initialised state), then measure many steps.
            ctl.step(&input);
            let (bytes, calls) = measure(|| {
                for s in 0..200 {
                    input.own.position.x += 1e-4 * (s % 7) as f64;
                    input.team_closed = s % 3 != 0;
                    input.inputs_valid = s % 50 != 0;
                    // Half the time robot 3 is lost and its body holds the cage (re-forming).
                    input.valid[3] = s % 2 == 0;
                    input.lost[3] = s % 2 == 1;
                    std::hint::black_box(ctl.step(std::hint::black_box(&input)));
                    let r = closure_test(&ClosureInput {
                        geometry: &geo,
                        object: input.object,
                        own: poses[0],
                        left: poses[n - 1],
                        right: poses[1],
                        overlap_threshold: -0.04,
                        angle_margin: 0.0,
                        contact_tolerance: 0.0,
                    });
                    std::hint::black_box(r);
                }
            });
            assert_eq!(
                (bytes, calls),
                (0, 0),
                "{shape:?} {kin:?}: {bytes} bytes in {calls} allocations"
            );
        }
    }
}
