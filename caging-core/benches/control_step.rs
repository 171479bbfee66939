//! One control step (ring ordering + closure test + control law) against object edges m and
//! team size n.
use caging_core::*;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use glam::DVec2;
use std::hint::black_box;

fn input_for(n: usize, radius: f64) -> ControlInput {
    let object = ObjectEstimate {
        position: DVec2::ZERO,
        theta: 0.2,
        delta: 0.05,
    };
    ControlInput::evenly_spaced(n, radius, object)
}

/// The benches' robot: a holonomic disc of 5 cm with the default controller.
fn disc_team_controller(object: &ConvexPolygon) -> Controller {
    Controller::new(
        ControllerConfig::default(),
        object,
        RobotShape::Disc { radius: 0.05 },
        Kinematics::Holonomic,
    )
    .unwrap()
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("step_vs_edges_n8");
    for m in [3usize, 4, 8, 16, 32] {
        let object = ConvexPolygon::regular(m, 0.5).unwrap();
        let mut ctl = disc_team_controller(&object);
        let input = input_for(8, ctl.slot_radius(8));
        g.bench_with_input(BenchmarkId::from_parameter(m), &input, |b, i| {
            b.iter(|| black_box(ctl.step(black_box(i))))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("step_vs_robots_m8");
    let object = ConvexPolygon::regular(8, 0.5).unwrap();
    for n in [3usize, 8, 16, 32, 64] {
        let mut ctl = disc_team_controller(&object);
        let input = input_for(n, ctl.slot_radius(n));
        g.bench_with_input(BenchmarkId::from_parameter(n), &input, |b, i| {
            b.iter(|| black_box(ctl.step(black_box(i))))
        });
    }
    g.finish();
    // The ring above closes, and a closed team skips the Approach slot (an O(n) sum): robots
    // three slot radii out stay in Approach, which computes it on every step.
    let mut g = c.benchmark_group("approach_step_vs_robots_m8");
    for n in [8usize, 64] {
        let mut ctl = disc_team_controller(&object);
        let input = input_for(n, 3.0 * ctl.slot_radius(n));
        ctl.step(&input);
        assert_eq!(
            ctl.mode(),
            Mode::Approach,
            "the bench must measure Approach"
        );
        g.bench_with_input(BenchmarkId::from_parameter(n), &input, |b, i| {
            b.iter(|| black_box(ctl.step(black_box(i))))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("closure_test_polygon_robot_m8");
    let geo = CageGeometry::new(
        &object,
        RobotShape::Polygon(ConvexPolygon::rectangle(0.2, 0.12).unwrap()),
    )
    .unwrap();
    let i = input_for(8, 0.7);
    g.bench_function("closure_test", |b| {
        b.iter(|| {
            black_box(closure_test(&ClosureInput {
                geometry: &geo,
                object: i.object,
                own: i.teammates[0],
                left: i.teammates[7],
                right: i.teammates[1],
                overlap_threshold: -0.04,
                angle_margin: 0.0,
                contact_tolerance: 0.0,
            }))
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
