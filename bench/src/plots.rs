//! The bench's SVG plots: latency against payload size per transport (log-log), and the agent
//! loops' wake lateness per team size with and without SCHED_FIFO.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::BenchReport;

/// The plots' colours (one per robot or per transport), shared by every SVG the tool draws
/// (the launcher's trajectory and loop plots use it too).
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

pub fn write_all(report: &BenchReport, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    if report.transport.iter().any(|t| t.skipped.is_none()) {
        for (name, pick) in [("latency_p50.svg", 0usize), ("latency_p99.svg", 1)] {
            let path = out.join(name);
            latency_svg(&path, report, pick)?;
            written.push(path);
        }
    }
    if !report.loops.is_empty() {
        let path = out.join("loops_summary.svg");
        loops_svg(&path, report)?;
        written.push(path);
    }
    Ok(written)
}

/// One line per (transport, mode): p50 (pick 0) or p99 (pick 1) against payload bytes.
fn latency_svg(path: &Path, report: &BenchReport, pick: usize) -> anyhow::Result<()> {
    let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for t in report.transport.iter().filter(|t| t.skipped.is_none()) {
        let key = format!("{} {}", t.transport, t.mode);
        let v = if pick == 0 { t.p50_us } else { t.p99_us };
        let point = (t.bytes as f64, v.max(0.01));
        match series.iter_mut().find(|(k, _)| *k == key) {
            Some((_, pts)) => pts.push(point),
            None => series.push((key, vec![point])),
        }
    }
    for (_, pts) in &mut series {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    let ymax = series
        .iter()
        .flat_map(|(_, p)| p.iter().map(|q| q.1))
        .fold(1.0, f64::max);
    let ymin = series
        .iter()
        .flat_map(|(_, p)| p.iter().map(|q| q.1))
        .fold(f64::INFINITY, f64::min)
        .min(1.0);
    let root = SVGBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let label = if pick == 0 { "p50" } else { "p99" };
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "one-way latency {label} against payload size (cross-process except crossbeam)"
            ),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(
            (32f64..2.0e6f64).log_scale(),
            (ymin * 0.5..ymax * 2.0).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("payload (bytes)")
        .y_desc(format!("{label} one-way latency (µs)"))
        .draw()?;
    for (i, (key, pts)) in series.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        // Waiting receivers dashed-looking (thinner) so poll and wait of one transport pair up.
        let width = if key.ends_with("poll") { 2 } else { 1 };
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(width)))?
            .label(key.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        chart.draw_series(pts.iter().map(|p| Circle::new(*p, 3, c.filled())))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Wake lateness p99 and max (worst agent) and compute p99 against n, normal and FIFO.
fn loops_svg(path: &Path, report: &BenchReport) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (1000, 650)).into_drawing_area();
    root.fill(&WHITE)?;
    let ymax = report
        .loops
        .iter()
        .map(|l| l.wake_late_max_us.max(l.compute_max_us))
        .fold(250.0, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "agent loops at 1 kHz: worst agent's wake lateness and compute (budget 200 µs)",
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d((2f64..48f64).log_scale(), (0.5f64..ymax * 2.0).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("agents n")
        .y_desc("µs")
        .draw()?;
    let mut i = 0;
    for sched in ["normal", "fifo:50"] {
        let rows: Vec<_> = report.loops.iter().filter(|l| l.sched == sched).collect();
        if rows.is_empty() {
            continue;
        }
        for (what, get) in [
            (
                "wake late p99",
                (|l: &super::LoopResult| l.wake_late_p99_us) as fn(&_) -> f64,
            ),
            ("wake late max", |l| l.wake_late_max_us),
            ("compute p99", |l| l.compute_p99_us),
        ] {
            let c = PALETTE[i % PALETTE.len()];
            i += 1;
            let pts: Vec<(f64, f64)> = rows.iter().map(|l| (l.n as f64, get(l).max(0.6))).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))?
                .label(format!("{sched} {what}"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, c.filled())))?;
        }
    }
    chart
        .draw_series(LineSeries::new(
            vec![(2.0, 200.0), (48.0, 200.0)],
            BLACK.stroke_width(1),
        ))?
        .label("budget 200 µs")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(1)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    root.present()?;
    Ok(())
}
