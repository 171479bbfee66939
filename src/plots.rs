//! `trajectory.svg` (paths, object and C-obstacle snapshots, as in the paper's Figs. 11-12) and
//! `loops.svg` (each agent's loop timing against its budget).

use std::path::Path;

use caging_core::ConvexPolygon;
use caging_runtime::ResolvedScenario;
use glam::DVec2;
use plotters::prelude::*;

use crate::report::{AgentEntry, TraceRow};

/// The plots' colours (one per robot or per transport), shared by every SVG the tool draws;
/// defined once, with the benchmarks' plots.
pub use caging_bench::PALETTE;

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn closed(points: &[DVec2]) -> Vec<(f64, f64)> {
    points
        .iter()
        .chain(points.first())
        .map(|p| (p.x, p.y))
        .collect()
}

/// Paths of the object and robots; at three snapshots (start, first closure, end) the object,
/// each robot's footprint, its C-obstacle A ⊕ (−O_θ) at the true orientation, and the closure
/// region (green: where the object's reference point is trapped). Dots on the object's path
/// give the truth at each monitored tick: caged in SE(2), caged at its orientation only, or
/// free.
pub fn trajectory_svg(
    path: &Path,
    resolved: &ResolvedScenario,
    object: &ConvexPolygon,
    trace: &[TraceRow],
) -> anyhow::Result<()> {
    if trace.is_empty() {
        anyhow::bail!("no trace rows to draw");
    }
    let n = resolved.robot_count();
    let outline: Vec<DVec2> = resolved
        .robot_footprint_vertices
        .iter()
        .map(|v| DVec2::new(v[0], v[1]))
        .collect();
    let goal = resolved.goal();
    let reach = object.circumradius() * 2.0 + 0.3;
    let (mut x0, mut x1, mut y0, mut y1) = (
        goal.x - reach,
        goal.x + reach,
        goal.y - reach,
        goal.y + reach,
    );
    for row in trace {
        x0 = x0.min(row.object[0] - reach);
        x1 = x1.max(row.object[0] + reach);
        y0 = y0.min(row.object[1] - reach);
        y1 = y1.max(row.object[1] + reach);
        for r in &row.robots {
            x0 = x0.min(r.pose[0] - 0.2);
            x1 = x1.max(r.pose[0] + 0.2);
            y0 = y0.min(r.pose[1] - 0.2);
            y1 = y1.max(r.pose[1] + 0.2);
        }
    }
    // Equal axis scales, so shapes are not distorted.
    let span = (x1 - x0).max(y1 - y0);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let root = SVGBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{}: trajectories and C-obstacles", resolved.scenario.name),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(
            cx - span / 2.0..cx + span / 2.0,
            cy - span / 2.0..cy + span / 2.0,
        )?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .light_line_style(WHITE)
        .draw()?;

    let first_closed = trace
        .iter()
        .position(|row| row.robots.iter().filter(|r| r.alive).all(|r| r.closed))
        .unwrap_or(trace.len() / 2);
    let snapshots = [0, first_closed, trace.len() - 1];
    for (s, &k) in snapshots.iter().enumerate() {
        let row = &trace[k];
        let shade = 0.25 + 0.25 * s as f64;
        for (i, r) in row.robots.iter().enumerate() {
            let rot = DVec2::from_angle(r.pose[2]);
            let centre = DVec2::new(r.pose[0], r.pose[1]);
            let footprint: Vec<DVec2> = outline.iter().map(|v| centre + rot.rotate(*v)).collect();
            let obstacle = caging_core::truth::c_obstacle(object, row.object[2], &footprint);
            let ring: Vec<DVec2> = obstacle
                .exterior()
                .points()
                .map(|p| DVec2::new(p.x(), p.y()))
                .collect();
            chart.draw_series(std::iter::once(PathElement::new(
                closed(&ring),
                colour(i).mix(shade).stroke_width(1),
            )))?;
            chart.draw_series(std::iter::once(Polygon::new(
                closed(&footprint),
                colour(i).mix(0.8).filled(),
            )))?;
        }
        let footprints: Vec<Vec<DVec2>> = row
            .robots
            .iter()
            .map(|r| {
                let rot = DVec2::from_angle(r.pose[2]);
                let centre = DVec2::new(r.pose[0], r.pose[1]);
                outline.iter().map(|v| centre + rot.rotate(*v)).collect()
            })
            .collect();
        for hole in caging_core::truth::closure_region(object, row.object[2], &footprints) {
            chart.draw_series(std::iter::once(Polygon::new(
                closed(&hole),
                GREEN.mix(0.35).filled(),
            )))?;
        }
        let body = object.transformed(DVec2::new(row.object[0], row.object[1]), row.object[2]);
        chart.draw_series(std::iter::once(Polygon::new(
            closed(&body),
            BLACK.mix(0.15 + 0.2 * s as f64).filled(),
        )))?;
    }
    for i in 0..n {
        chart
            .draw_series(LineSeries::new(
                trace
                    .iter()
                    .map(|row| (row.robots[i].pose[0], row.robots[i].pose[1])),
                colour(i).stroke_width(1),
            ))?
            .label(format!("robot-{i}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], colour(i)));
    }
    chart
        .draw_series(LineSeries::new(
            trace.iter().map(|row| (row.object[0], row.object[1])),
            BLACK.stroke_width(2),
        ))?
        .label("object")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLACK));
    // The truth along the object's path, on the ticks the SE(2) check ran: caged even when
    // free to rotate (SE(2)), caged only at its true orientation, or not caged.
    type Pick = fn(&TraceRow) -> bool;
    let verdicts: [(&str, RGBColor, Pick); 3] = [
        ("caged in SE(2)", GREEN, |r| r.se2_caged == Some(true)),
        ("caged at fixed θ only", RGBColor(255, 140, 0), |r| {
            r.caged && r.se2_caged == Some(false)
        }),
        ("not caged", RED, |r| !r.caged && r.se2_caged.is_some()),
    ];
    for (label, c, pick) in verdicts {
        chart
            .draw_series(
                trace
                    .iter()
                    .filter(|r| pick(r))
                    .map(|r| Circle::new((r.object[0], r.object[1]), 2, c.filled())),
            )?
            .label(format!("object: {label}"))
            .legend(move |(x, y)| Circle::new((x + 7, y), 3, c.filled()));
    }
    let tolerance = resolved.scenario.goal.tolerance_m;
    chart
        .draw_series(std::iter::once(PathElement::new(
            (0..=48)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 48.0;
                    (goal.x + tolerance * a.cos(), goal.y + tolerance * a.sin())
                })
                .collect::<Vec<_>>(),
            RED.stroke_width(2),
        )))?
        .label("goal")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], RED));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Each agent's histograms of compute time and wake-up lateness (cycles per doubling bucket,
/// log-log) against its budget; agents that died before writing theirs show p50/p99/max marks.
pub fn loops_svg(path: &Path, agents: &[AgentEntry]) -> anyhow::Result<()> {
    if agents.is_empty() {
        anyhow::bail!("no agents to draw");
    }
    let root = SVGBackend::new(path, (1100, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 2));
    for (panel, (title, compute)) in panels.iter().zip([
        ("compute time per cycle", true),
        ("wake-up lateness", false),
    ]) {
        let buckets = |a: &AgentEntry| {
            if compute {
                a.histograms.compute.clone()
            } else {
                a.histograms.wake_late.clone()
            }
        };
        let budget_max = agents.iter().map(|a| a.budget_ms * 1e3).fold(1.0, f64::max);
        let x_max = agents
            .iter()
            .flat_map(|a| {
                buckets(a)
                    .into_iter()
                    .filter(|b| b.count > 0)
                    .map(|b| b.upper_us)
            })
            .fold(budget_max, f64::max)
            * 2.0;
        let y_max = agents
            .iter()
            .flat_map(|a| buckets(a).into_iter().map(|b| b.count))
            .max()
            .unwrap_or(1)
            .max(1) as f64
            * 2.0;
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{title} (µs)"), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d((0.5..x_max).log_scale(), (0.8..y_max).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("µs (doubling buckets)")
            .y_desc("cycles")
            .draw()?;
        for (i, a) in agents.iter().enumerate() {
            let points: Vec<(f64, f64)> = buckets(a)
                .iter()
                .filter(|b| b.count > 0)
                .map(|b| (b.upper_us * 0.75, b.count as f64))
                .collect();
            let series = chart.draw_series(LineSeries::new(points, colour(i).stroke_width(2)))?;
            if i < 12 {
                series
                    .label(a.name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], colour(i)));
            }
        }
        for a in agents {
            let budget = a.budget_ms * 1e3;
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(budget, 0.8), (budget, y_max)],
                BLACK.stroke_width(1),
            )))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.titled(
        "agent loops: histograms per agent; black line = budget",
        ("sans-serif", 14),
    )?;
    root.present()?;
    Ok(())
}
