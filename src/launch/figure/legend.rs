//! The figure's legend: the region, the counts per class and the chosen
//! launch pose.

use plotters::coord::Shift;
use plotters::prelude::*;

use plotters::style::RGBAColor;

use super::{
    CHOSEN, CLASSES, FONT_FAMILY, FigureError, OFF_SLICE_GREY, RegionView, SLICE_GREY, class_color,
    class_label, class_name, wrapped_deg,
};
use crate::launch::search::{Candidate, CandidateClass, Classified};

pub(super) fn draw_legend(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    classified: &[Classified],
    view: &RegionView,
    chosen: Option<&Candidate>,
    err: &impl Fn(&dyn std::fmt::Display) -> FigureError,
) -> Result<(), FigureError> {
    let font = |size: u32| (FONT_FAMILY, size).into_font().color(&BLACK);
    let x0 = 14;
    let mut y = 40;
    let row = 34;
    area.draw_text("Legend", &font(22), (x0, y))
        .map_err(|e| err(&e))?;
    y += row + 6;
    let swatch = |y: i32| [(x0, y), (x0 + 22, y + 22)];
    for class in CLASSES {
        let style = if class == CandidateClass::Blocked {
            class_color(class).stroke_width(2)
        } else {
            class_color(class).filled()
        };
        area.draw(&Rectangle::new(swatch(y), style))
            .map_err(|e| err(&e))?;
        area.draw_text(class_label(class), &font(16), (x0 + 34, y + 2))
            .map_err(|e| err(&e))?;
        y += row;
    }
    area.draw(&Circle::new(
        (x0 + 11, y + 11),
        7,
        class_color(CandidateClass::Valid).filled(),
    ))
    .map_err(|e| err(&e))?;
    for (k, line) in [
        "valid off the slice: at another z (top view),",
        "at another y (side view)",
    ]
    .into_iter()
    .enumerate()
    {
        area.draw_text(line, &font(16), (x0 + 34, y + 2 + 20 * k as i32))
            .map_err(|e| err(&e))?;
    }
    y += row + 20;
    let items: [(RGBAColor, &str); 2] = [
        (SLICE_GREY.to_rgba(), "occupied voxel in the slice"),
        (OFF_SLICE_GREY.to_rgba(), "occupied voxel off the slice"),
    ];
    for (color, label) in items {
        area.draw(&Rectangle::new(swatch(y), color.filled()))
            .map_err(|e| err(&e))?;
        area.draw_text(label, &font(16), (x0 + 34, y + 2))
            .map_err(|e| err(&e))?;
        y += row;
    }
    area.draw(&Rectangle::new(swatch(y), BLACK.stroke_width(1)))
        .map_err(|e| err(&e))?;
    area.draw_text("search region", &font(16), (x0 + 34, y + 2))
        .map_err(|e| err(&e))?;
    y += row;
    area.draw(&Cross::new((x0 + 11, y + 11), 10, BLACK.stroke_width(4)))
        .map_err(|e| err(&e))?;
    area.draw_text("L0, the nominal launch pose", &font(16), (x0 + 34, y + 2))
        .map_err(|e| err(&e))?;
    y += row;
    area.draw(&Circle::new((x0 + 11, y + 11), 10, CHOSEN.stroke_width(4)))
        .map_err(|e| err(&e))?;
    area.draw_text(
        "chosen launch pose (tick: MAV forward)",
        &font(16),
        (x0 + 34, y + 2),
    )
    .map_err(|e| err(&e))?;
    y += row + 20;

    let total = classified.len();
    let (searched, beyond) = classified.split_at(view.examined.min(total));
    let count = |part: &[Classified], class| part.iter().filter(|c| c.class == class).count();
    let mut lines = vec![
        format!("{total} candidates (cells × yaws)"),
        format!("examined by the search: {}", searched.len()),
    ];
    for class in CLASSES {
        let n = count(searched, class);
        let name = if class == CandidateClass::Valid {
            "chosen".to_owned()
        } else {
            class_name(class).replace('_', " ")
        };
        lines.push(format!("    {name}: {n}"));
    }
    if !beyond.is_empty() {
        lines.push(format!("beyond the chosen (checks 1–3): {}", beyond.len()));
        for class in CLASSES {
            let n = count(beyond, class);
            if n > 0 {
                lines.push(format!("    {}: {n}", class_name(class).replace('_', " ")));
            }
        }
    }
    lines.push(String::new());
    match chosen {
        Some(c) => {
            let l = c.lattice;
            let off = l.map(|i| f64::from(i) * view.voxel_m);
            let p = c.world_from_mav.translation.vector;
            lines.push("Chosen launch pose:".to_owned());
            lines.push(format!(
                "    from L0: x {:+.2}, y {:+.2}, z {:+.2} m",
                off[0], off[1], off[2]
            ));
            lines.push(format!("    world: ({:.2}, {:.2}, {:.2}) m", p.x, p.y, p.z));
            lines.push(format!(
                "    yaw {:.0}° (world), {:.3} m from L0",
                wrapped_deg(c.yaw_rad),
                c.distance_m
            ));
            lines.push("    (ring projected onto both views)".to_owned());
        }
        None => lines.push("No feasible launch pose.".to_owned()),
    }
    for line in &lines {
        area.draw_text(line, &font(16), (x0, y))
            .map_err(|e| err(&e))?;
        y += 26;
    }
    Ok(())
}
