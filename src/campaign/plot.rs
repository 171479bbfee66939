//! `success.svg`: the campaign's success rate against team size and against perception noise.

use std::path::Path;

use plotters::prelude::*;

use super::Bin;
use crate::plots::PALETTE;

/// Two panels of bars, one per bin, labelled with successes/trials.
pub fn success_svg(path: &Path, by_robots: &[Bin], by_noise: &[Bin]) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (1100, 450)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 2));
    for (k, (panel, (title, bins))) in panels
        .iter()
        .zip([
            ("success against team size n", by_robots),
            ("success against noise level u (sigma = u x max)", by_noise),
        ])
        .enumerate()
    {
        let colour = PALETTE[k % PALETTE.len()];
        let count = bins.len().max(1) as f64;
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(10)
            .y_label_area_size(45)
            .build_cartesian_2d(-0.5..count - 0.5, -0.15..1.1)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("success rate")
            .y_label_formatter(&|y| format!("{:.0}%", 100.0 * y))
            .draw()?;
        for (i, bin) in bins.iter().enumerate() {
            let x = i as f64;
            if let Some(rate) = bin.success_rate() {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x - 0.35, 0.0), (x + 0.35, rate)],
                    colour.mix(0.8).filled(),
                )))?;
            }
            chart.draw_series(std::iter::once(Text::new(
                bin.label.clone(),
                (x - 0.3, -0.04),
                ("sans-serif", 14),
            )))?;
            chart.draw_series(std::iter::once(Text::new(
                format!("{}/{}", bin.successes, bin.trials),
                (x - 0.2, bin.success_rate().unwrap_or(0.0) + 0.06),
                ("sans-serif", 13),
            )))?;
        }
    }
    root.present()?;
    Ok(())
}
