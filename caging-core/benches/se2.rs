//! The truth monitor's cost per check: the SE(2) certificate (orientation slices, built as
//! the search reaches them) beside the translation-only check, for n = 8 and n = 32 disc
//! robots around the object, in the two cases that bound it: a cage that blocks rotation
//! (few slices built) and a cage the object spins in (every slice built). `se2` is the check
//! the monitor runs (the tube certificate, then the slices); `se2_slices` the slice search
//! alone, as for a cage the tube cannot certify.
use caging_core::se2::{DEFAULT_SLICES, object_caged_se2_footprints, sliced_se2_footprints};
use caging_core::truth::{footprint, object_caged_footprints};
use caging_core::{ConvexPolygon, Pose, RobotShape};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use glam::DVec2;
use std::f64::consts::TAU;
use std::hint::black_box;

const RADIUS: f64 = 0.05;

/// n disc footprints evenly around the object at θ = 0, each `clearance` beyond its boundary
/// (or on a circle of `ring` metres when given).
fn ring_of(object: &ConvexPolygon, n: usize, clearance: f64, ring: Option<f64>) -> Vec<Vec<DVec2>> {
    (0..n)
        .map(|k| {
            let dir = DVec2::from_angle(k as f64 * TAU / n as f64 + 0.1);
            let at = ring.unwrap_or(object.support(dir) + RADIUS + clearance);
            footprint(
                &RobotShape::Disc { radius: RADIUS },
                Pose::new(dir * at, 0.0),
            )
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let rectangle = ConvexPolygon::rectangle(0.6, 0.3).unwrap();
    let hexagon = ConvexPolygon::regular(6, 0.3).unwrap();
    let pose = Pose::new(DVec2::ZERO, 0.0);
    for n in [8usize, 32] {
        let cases = [
            (
                "rotation_blocked",
                &rectangle,
                ring_of(&rectangle, n, 0.01, None),
            ),
            (
                "spinning",
                &hexagon,
                ring_of(&hexagon, n, 0.0, Some(0.3 + RADIUS + 0.02)),
            ),
        ];
        for (name, object, bodies) in cases {
            let verdict = object_caged_se2_footprints(object, pose, &bodies, DEFAULT_SLICES);
            assert!(verdict.caged, "{name} n={n}: the bench case must be a cage");
            let sliced = sliced_se2_footprints(object, pose, &bodies, DEFAULT_SLICES);
            assert!(sliced.caged, "{name} n={n}: the slices must certify it too");
            println!(
                "{name} n={n}: {} of {DEFAULT_SLICES} slices built ({} by the slices alone)",
                verdict.slices_built, sliced.slices_built
            );
            let mut g = c.benchmark_group(format!("truth_check_{name}"));
            g.bench_with_input(BenchmarkId::new("translation", n), &bodies, |b, f| {
                b.iter(|| black_box(object_caged_footprints(object, pose, black_box(f))))
            });
            g.bench_with_input(BenchmarkId::new("se2", n), &bodies, |b, f| {
                b.iter(|| {
                    black_box(object_caged_se2_footprints(
                        object,
                        pose,
                        black_box(f),
                        DEFAULT_SLICES,
                    ))
                })
            });
            g.bench_with_input(BenchmarkId::new("se2_slices", n), &bodies, |b, f| {
                b.iter(|| {
                    black_box(sliced_se2_footprints(
                        object,
                        pose,
                        black_box(f),
                        DEFAULT_SLICES,
                    ))
                })
            });
            g.finish();
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
