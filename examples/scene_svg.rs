//! Draws the scene of a recorded run as an SVG, from the recording alone: the `/scene`
//! SceneUpdates placed by the `/tf` frames, as Foxglove's 3D panel shows them from above.
//! README's screenshot is made with it:
//!
//! ```text
//! cargo run --example scene_svg -- RUN/run.mcap foxglove/scene.svg
//! ```
//!
//! It draws the first scene in which the robots enclose the object (a closure region), or the
//! last one, and the object's path up to then.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, bail};
use caging::recording::{SCENE, TF};
use foxglove::Decode;
use foxglove::messages::{Color as SceneColour, FrameTransforms, Point3, SceneEntity, SceneUpdate};
use plotters::prelude::*;

/// A frame's pose in the world: position and heading.
#[derive(Clone, Copy)]
struct Planar {
    x: f64,
    y: f64,
    theta: f64,
}

impl Planar {
    fn apply(&self, p: &Point3) -> (f64, f64) {
        let (s, c) = self.theta.sin_cos();
        (self.x + c * p.x - s * p.y, self.y + s * p.x + c * p.y)
    }
}

const WORLD: Planar = Planar {
    x: 0.0,
    y: 0.0,
    theta: 0.0,
};

fn rgb(c: Option<SceneColour>) -> RGBAColor {
    let c = c.unwrap_or(SceneColour {
        r: 0.5,
        g: 0.5,
        b: 0.5,
        a: 1.0,
    });
    let byte = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    RGBAColor(byte(c.r), byte(c.g), byte(c.b), c.a)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [recording, output] = args.as_slice() else {
        bail!("usage: scene_svg RUN/run.mcap OUT.svg");
    };
    let bytes = std::fs::read(recording).with_context(|| format!("cannot read {recording}"))?;
    let mut frames: BTreeMap<String, Planar> = BTreeMap::new();
    let mut path: Vec<(f64, f64)> = Vec::new();
    let mut chosen: Option<(SceneUpdate, BTreeMap<String, Planar>)> = None;
    for message in mcap::MessageStream::new(&bytes)? {
        let message = message?;
        if message.channel.topic == TF {
            for t in FrameTransforms::decode(&message.data[..])?.transforms {
                let (Some(p), Some(q)) = (t.translation, t.rotation) else {
                    continue;
                };
                let theta = 2.0 * q.z.atan2(q.w);
                if t.child_frame_id == "object" {
                    path.push((p.x, p.y));
                }
                frames.insert(
                    t.child_frame_id,
                    Planar {
                        x: p.x,
                        y: p.y,
                        theta,
                    },
                );
            }
        } else if message.channel.topic == SCENE {
            let scene = SceneUpdate::decode(&message.data[..])?;
            let enclosed = scene
                .entities
                .iter()
                .any(|e| e.id == "closure_region" && !e.lines.is_empty());
            chosen = Some((scene, frames.clone()));
            if enclosed {
                break;
            }
        }
    }
    let Some((scene, frames)) = chosen else {
        bail!("{recording} has no {SCENE} messages");
    };
    draw(&scene, &frames, &path, Path::new(output))?;
    println!("{output}: {} entities drawn", scene.entities.len());
    Ok(())
}

fn draw(
    scene: &SceneUpdate,
    frames: &BTreeMap<String, Planar>,
    path: &[(f64, f64)],
    output: &Path,
) -> anyhow::Result<()> {
    let place = |e: &SceneEntity| frames.get(&e.frame_id).copied().unwrap_or(WORLD);
    let outline = |e: &SceneEntity, points: &[Point3]| -> Vec<(f64, f64)> {
        let frame = place(e);
        points.iter().map(|p| frame.apply(p)).collect()
    };
    // The view: everything drawn, with a margin, in equal scales.
    let mut all: Vec<(f64, f64)> = path.to_vec();
    for e in &scene.entities {
        for line in &e.lines {
            all.extend(outline(e, &line.points));
        }
        for tri in &e.triangles {
            all.extend(outline(e, &tri.points));
        }
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in &all {
        (x0, x1, y0, y1) = (x0.min(*x), x1.max(*x), y0.min(*y), y1.max(*y));
    }
    let span = (x1 - x0).max(y1 - y0) + 0.3;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let root = SVGBackend::new(output, (800, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "caging: the scene of a recorded run (/scene, /tf)",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(
            (cx - span / 2.0)..(cx + span / 2.0),
            (cy - span / 2.0)..(cy + span / 2.0),
        )?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    chart.draw_series(std::iter::once(PathElement::new(
        path.to_vec(),
        RGBColor(120, 120, 120).stroke_width(1),
    )))?;
    for e in &scene.entities {
        for tri in &e.triangles {
            let points = outline(e, &tri.points);
            for corners in points.chunks_exact(3) {
                chart.draw_series(std::iter::once(Polygon::new(
                    corners.to_vec(),
                    rgb(tri.color).filled(),
                )))?;
            }
        }
        for line in &e.lines {
            let mut points = outline(e, &line.points);
            if let Some(first) = points.first().copied() {
                points.push(first); // every line of the scene is a loop
            }
            let width = (line.thickness * 400.0).round().max(1.0) as u32;
            chart.draw_series(std::iter::once(PathElement::new(
                points,
                rgb(line.color).stroke_width(width),
            )))?;
        }
        for text in &e.texts {
            let (x, y) = place(e).apply(&Point3::default());
            chart.draw_series(std::iter::once(Text::new(
                text.text.clone(),
                (x + 0.08, y + 0.08),
                ("sans-serif", 14).into_font().color(&rgb(text.color)),
            )))?;
        }
    }
    root.present()?;
    Ok(())
}
