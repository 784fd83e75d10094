//! The launch region at a glance (the paper's Figure 7): a PNG with a top
//! view (x–y) and a side view (x–z) through L0 in the lattice frame, and the
//! same classification as JSON for 3-D viewers.
//!
//! Each panel is a slice one lattice cell thick through L0: the cells of
//! the slice are coloured by the best class any yaw reached there (valid,
//! then without a path, unreachable, takeoff-unsafe, blocked: the order of
//! the checks a candidate got through), the occupied map voxels that meet
//! the slice are dark grey and those elsewhere in the view light grey
//! (seen through the slice). Both panels share the x axis and one metre
//! scale, so they line up like a drawing's plan and elevation.
//!
//! Text is drawn with DejaVu Sans embedded in the binary
//! (`src/launch/fonts/`), so a figure never depends on the machine's fonts.
//! Unlike the search itself, this module writes files.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nalgebra::{Point3, Vector3};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use serde_json::json;

use mavlaunch_hal::Pose;

use super::search::{Candidate, CandidateClass, Classified};

mod legend;

use legend::draw_legend;

/// DejaVu Sans 2.37, unmodified (licence in `fonts/` beside this file).
static FONT_TTF: &[u8] = include_bytes!("fonts/DejaVuSans.ttf");
/// The family every text style of a figure names.
const FONT_FAMILY: &str = "sans-serif";

#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    #[error("the embedded font does not load")]
    Font,
    #[error("drawing {}: {message}", path.display())]
    Draw { path: PathBuf, message: String },
    #[error("writing {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Where the figure's lattice sits and how big its cells are.
#[derive(Debug, Clone, PartialEq)]
pub struct RegionView {
    /// Heading line of the figure, e.g. the mission's name.
    pub title: String,
    /// L0's position, the site's heading, level.
    pub world_from_lattice: Pose,
    /// The lattice step.
    pub voxel_m: f64,
    /// The edge of the occupied map voxels given.
    pub map_voxel_m: f64,
    /// How many of the classified candidates (nearest first, as the
    /// search takes them) the search examined: their classes are its
    /// verdicts, check 4's included; those after them got checks 1–3 only.
    pub examined: usize,
}

/// Registers the embedded font once per process.
fn font_ready() -> Result<(), FigureError> {
    static READY: OnceLock<bool> = OnceLock::new();
    let ok = *READY.get_or_init(|| register_font(FONT_FAMILY, FontStyle::Normal, FONT_TTF).is_ok());
    if ok { Ok(()) } else { Err(FigureError::Font) }
}

/// Rank of a class in "best over yaws": later checks passed rank higher.
fn rank(class: CandidateClass) -> u8 {
    match class {
        CandidateClass::Blocked => 0,
        CandidateClass::TakeoffUnsafe => 1,
        CandidateClass::Unreachable => 2,
        CandidateClass::HeldCollides => 3,
        CandidateClass::PathInfeasible => 4,
        CandidateClass::Valid => 5,
    }
}

/// Every class, best first (the legend's order).
pub const CLASSES: [CandidateClass; 6] = [
    CandidateClass::Valid,
    CandidateClass::PathInfeasible,
    CandidateClass::HeldCollides,
    CandidateClass::Unreachable,
    CandidateClass::TakeoffUnsafe,
    CandidateClass::Blocked,
];

/// The class's name in files.
pub fn class_name(class: CandidateClass) -> &'static str {
    match class {
        CandidateClass::Blocked => "blocked",
        CandidateClass::TakeoffUnsafe => "takeoff_unsafe",
        CandidateClass::Unreachable => "unreachable",
        CandidateClass::HeldCollides => "held_collides",
        CandidateClass::Valid => "valid",
        CandidateClass::PathInfeasible => "path_infeasible",
    }
}

fn class_label(class: CandidateClass) -> &'static str {
    match class {
        CandidateClass::Valid => "valid (checks 1–3 pass)",
        CandidateClass::PathInfeasible => "no collision-free path (check 4)",
        CandidateClass::HeldCollides => "collides with the MAV held (check 3)",
        CandidateClass::Unreachable => "unreachable: no IK solution (check 3)",
        CandidateClass::TakeoffUnsafe => "takeoff unsafe: the MAV's dip hits (check 2)",
        CandidateClass::Blocked => "blocked: the MAV body collides (check 1)",
    }
}

/// The class's colour in `launch-region.png` (and in the recording).
pub fn class_color(class: CandidateClass) -> RGBColor {
    match class {
        CandidateClass::Valid => RGBColor(31, 100, 220),
        CandidateClass::PathInfeasible => RGBColor(140, 60, 190),
        CandidateClass::HeldCollides => RGBColor(200, 70, 140),
        CandidateClass::Unreachable => RGBColor(215, 40, 40),
        CandidateClass::TakeoffUnsafe => RGBColor(245, 145, 20),
        CandidateClass::Blocked => RGBColor(175, 175, 175),
    }
}

const SLICE_GREY: RGBColor = RGBColor(95, 95, 95);
const OFF_SLICE_GREY: RGBColor = RGBColor(215, 215, 215);
/// The chosen launch's colour.
pub const CHOSEN: RGBColor = RGBColor(0, 170, 70);

/// One of the two panels: which lattice axes it shows.
#[derive(Debug, Clone, Copy)]
struct Panel {
    /// The vertical axis of the panel (1 = y for the top view, 2 = z for
    /// the side view); the horizontal one is always x.
    up: usize,
    /// The axis the slice is cut across.
    across: usize,
    caption: &'static str,
    up_label: &'static str,
}

const TOP: Panel = Panel {
    up: 1,
    across: 2,
    caption: "Top view (x–y): the slice z = 0 through L0",
    up_label: "y from L0 (m), left",
};
const SIDE: Panel = Panel {
    up: 2,
    across: 1,
    caption: "Side view (x–z): the slice y = 0 through L0",
    up_label: "z from L0 (m), up",
};
const X_LABEL: &str = "x from L0 (m), carrier forward";

/// Image layout, in pixels.
const WIDTH_PX: u32 = 1500;
const HEADER_PX: u32 = 84;
const PLOTS_PX: u32 = 1060;
const MARGIN_PX: u32 = 14;
const X_LABELS_PX: u32 = 56;
const Y_LABELS_PX: u32 = 84;
/// Room a panel caption takes (text and padding).
const CAPTION_PX: u32 = 36;
const MAX_PLOTS_HEIGHT_PX: f64 = 1500.0;

/// Best class per lattice cell of a slice, keyed by the cell's offsets
/// along (x, up); with `whole_column`, over every cell across the slice
/// too (what the panel would show projected).
fn best_per_cell(
    classified: &[Classified],
    panel: Panel,
    whole_column: bool,
) -> HashMap<(i32, i32), CandidateClass> {
    let mut best: HashMap<(i32, i32), CandidateClass> = HashMap::new();
    for c in classified {
        let l = c.candidate.lattice;
        if l[panel.across] != 0 && !whole_column {
            continue;
        }
        best.entry((l[0], l[panel.up]))
            .and_modify(|b| {
                if rank(c.class) > rank(*b) {
                    *b = c.class;
                }
            })
            .or_insert(c.class);
    }
    best
}

fn draw_error(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> FigureError + '_ {
    move |e| FigureError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Half extents (x, y, z) of the view: the candidates' reach plus room
/// around it.
fn view_half_extents(classified: &[Classified], voxel_m: f64) -> Vector3<f64> {
    let mut reach = Vector3::repeat(0.0_f64);
    for c in classified {
        for i in 0..3 {
            reach[i] = reach[i].max(f64::from(c.candidate.lattice[i].unsigned_abs()) * voxel_m);
        }
    }
    let room = (3.0 * voxel_m).max(0.10);
    reach.map(|r| r + voxel_m / 2.0 + room)
}

/// Draws the figure to `path` (PNG). `occupied_in_world` are the centres
/// of the map's occupied voxels (those far from the region are skipped);
/// `chosen` is marked when given.
///
/// # Errors
/// The font does not load, or drawing or writing the file fails.
pub fn write_region_png(
    path: &Path,
    classified: &[Classified],
    view: &RegionView,
    occupied_in_world: impl IntoIterator<Item = Point3<f64>>,
    chosen: Option<&Candidate>,
) -> Result<(), FigureError> {
    font_ready()?;
    let err = draw_error(path);
    let v = if view.voxel_m.is_finite() && view.voxel_m > 0.0 {
        view.voxel_m
    } else {
        0.05
    };
    let half = view_half_extents(classified, v);
    // One metre scale for both panels, x shared.
    let inner_w = f64::from(PLOTS_PX - 2 * MARGIN_PX - Y_LABELS_PX);
    let scale = (inner_w / (2.0 * half.x)).min(MAX_PLOTS_HEIGHT_PX / (2.0 * (half.y + half.z)));
    let x_half = inner_w / scale / 2.0;
    let chrome = f64::from(2 * MARGIN_PX + X_LABELS_PX + CAPTION_PX);
    let top_px = (2.0 * half.y * scale + chrome).ceil() as u32;
    let side_px = (2.0 * half.z * scale + chrome).ceil() as u32;
    let height = HEADER_PX + top_px + side_px;

    let lattice_from_world = view.world_from_lattice.inverse();
    let mv = if view.map_voxel_m.is_finite() && view.map_voxel_m > 0.0 {
        view.map_voxel_m
    } else {
        v
    };
    let occupied: Vec<Point3<f64>> = occupied_in_world
        .into_iter()
        .map(|p| lattice_from_world * p)
        .filter(|p| {
            p.iter().all(|c| c.is_finite())
                && p.x.abs() < x_half + mv
                && p.y.abs() < half.y + mv
                && p.z.abs() < half.z + mv
        })
        .collect();

    let root = BitMapBackend::new(path, (WIDTH_PX, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (header, body) = root.split_vertically(HEADER_PX);
    let (plots, legend) = body.split_horizontally(PLOTS_PX);
    let (top, side) = plots.split_vertically(top_px);

    let text = |size: u32| (FONT_FAMILY, size).into_font().color(&BLACK);
    header
        .draw_text(&view.title, &text(30), (18, 10))
        .map_err(|e| err(&e))?;
    let l0 = view.world_from_lattice.translation.vector;
    let sub = format!(
        "Launch candidates around L0 = ({:.2}, {:.2}, {:.2}) m (world), lattice {:.2} m, \
         each cell coloured by its best class over the yaws tried",
        l0.x, l0.y, l0.z, v
    );
    header
        .draw_text(&sub, &text(17), (18, 50))
        .map_err(|e| err(&e))?;

    let lattice_yaw_rad = view.world_from_lattice.rotation.euler_angles().2;
    for (area, panel) in [(&top, TOP), (&side, SIDE)] {
        draw_panel(
            area,
            panel,
            classified,
            v,
            mv,
            x_half,
            scale,
            &occupied,
            chosen,
            lattice_yaw_rad,
            &err,
        )?;
    }
    draw_legend(&legend, classified, view, chosen, &err)?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    panel: Panel,
    classified: &[Classified],
    v: f64,
    mv: f64,
    x_half: f64,
    scale: f64,
    occupied: &[Point3<f64>],
    chosen: Option<&Candidate>,
    lattice_yaw_rad: f64,
    err: &impl Fn(&dyn std::fmt::Display) -> FigureError,
) -> Result<(), FigureError> {
    let font = |size: u32| (FONT_FAMILY, size).into_font().color(&BLACK);
    let area = area.titled(panel.caption, font(21)).map_err(|e| err(&e))?;
    // The vertical range follows from the pixels left, at the shared scale.
    let (_, h) = area.dim_in_pixel();
    let inner_h = f64::from(h.saturating_sub(2 * MARGIN_PX + X_LABELS_PX).max(1));
    let up_half = inner_h / scale / 2.0;
    let mut chart = ChartBuilder::on(&area)
        .margin(MARGIN_PX)
        .x_label_area_size(X_LABELS_PX)
        .y_label_area_size(Y_LABELS_PX)
        .build_cartesian_2d(-x_half..x_half, -up_half..up_half)
        .map_err(|e| err(&e))?;
    // Ticks at zero may come out as -0.00 (or -1e-17): print them as 0.00.
    let fmt = |x: &f64| format!("{:.2}", if x.abs() < 5e-3 { 0.0 } else { *x });
    chart
        .configure_mesh()
        .x_desc(X_LABEL)
        .y_desc(panel.up_label)
        .x_label_formatter(&fmt)
        .y_label_formatter(&fmt)
        .label_style(font(15))
        .axis_desc_style(font(18))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()
        .map_err(|e| err(&e))?;

    // Occupied voxels: seen through the slice first, then in it.
    let slab = (v + mv) / 2.0 - 1e-9;
    let square = |x: f64, y: f64, half: f64| [(x - half, y - half), (x + half, y + half)];
    let (off, on): (Vec<&Point3<f64>>, Vec<&Point3<f64>>) =
        occupied.iter().partition(|p| p[panel.across].abs() >= slab);
    for (points, color) in [(off, OFF_SLICE_GREY), (on, SLICE_GREY)] {
        chart
            .draw_series(
                points
                    .iter()
                    .map(|p| Rectangle::new(square(p.x, p[panel.up], mv / 2.0), color.filled())),
            )
            .map_err(|e| err(&e))?;
    }

    // The search region: the hull of the candidate cells.
    let mut hull: Option<[f64; 4]> = None;
    for c in classified {
        let (x, u) = (
            f64::from(c.candidate.lattice[0]) * v,
            f64::from(c.candidate.lattice[panel.up]) * v,
        );
        let b = hull.get_or_insert([x, x, u, u]);
        *b = [b[0].min(x), b[1].max(x), b[2].min(u), b[3].max(u)];
    }
    if let Some([x0, x1, u0, u1]) = hull {
        let h = v / 2.0;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x0 - h, u0 - h), (x1 + h, u1 + h)],
                BLACK.stroke_width(1),
            )))
            .map_err(|e| err(&e))?;
    }

    // Candidate cells of the slice.
    let cells = best_per_cell(classified, panel, false);
    let columns = best_per_cell(classified, panel, true);
    let mut ordered: Vec<_> = cells.iter().map(|(&k, &c)| (k, c)).collect();
    ordered.sort_by_key(|&((i, j), class)| (rank(class), i, j));
    let cell = 0.36 * v;
    chart
        .draw_series(ordered.iter().map(|&((i, j), class)| {
            let (x, u) = (f64::from(i) * v, f64::from(j) * v);
            let style = if class == CandidateClass::Blocked {
                class_color(class).stroke_width(2)
            } else {
                class_color(class).filled()
            };
            Rectangle::new(square(x, u, cell), style)
        }))
        .map_err(|e| err(&e))?;
    // A dot where the slice has no valid pose but its column has one.
    let dot = px_of(0.14 * v, scale);
    chart
        .draw_series(
            ordered
                .iter()
                .filter(|&&(k, class)| {
                    class != CandidateClass::Valid
                        && columns.get(&k) == Some(&CandidateClass::Valid)
                })
                .flat_map(|&((i, j), _)| {
                    let at = (f64::from(i) * v, f64::from(j) * v);
                    [
                        Circle::new(at, dot + 2, WHITE.filled()),
                        Circle::new(at, dot, class_color(CandidateClass::Valid).filled()),
                    ]
                }),
        )
        .map_err(|e| err(&e))?;

    // L0, and the chosen pose (projected onto the panel) with its heading.
    let px = |m: f64| px_of(m, scale);
    chart
        .draw_series(std::iter::once(Cross::new(
            (0.0, 0.0),
            px(0.35 * v),
            BLACK.stroke_width(4),
        )))
        .map_err(|e| err(&e))?;
    if let Some(c) = chosen {
        let (x, u) = (
            f64::from(c.lattice[0]) * v,
            f64::from(c.lattice[panel.up]) * v,
        );
        let ring = px(0.62 * v);
        chart
            .draw_series([
                Circle::new((x, u), ring + 2, WHITE.stroke_width(7)),
                Circle::new((x, u), ring, CHOSEN.stroke_width(4)),
            ])
            .map_err(|e| err(&e))?;
        if panel.up == 1 {
            // The MAV's forward axis, relative to the lattice.
            let heading = c.yaw_rad - lattice_yaw_rad;
            let tip = (x + 0.9 * v * heading.cos(), u + 0.9 * v * heading.sin());
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x, u), tip],
                    CHOSEN.stroke_width(4),
                )))
                .map_err(|e| err(&e))?;
        }
    }
    Ok(())
}

/// A length in pixels at `scale`, at least 4.
fn px_of(length_m: f64, scale: f64) -> i32 {
    (length_m * scale).round().max(4.0) as i32
}

/// An angle wrapped to (−180°, 180°], in degrees, for people and files.
pub fn wrapped_deg(angle_rad: f64) -> f64 {
    let d = angle_rad.sin().atan2(angle_rad.cos()).to_degrees();
    if d <= -180.0 { d + 360.0 } else { d }
}

/// Writes the classification as JSON (`mavlaunch-launch-region/1`): every
/// candidate's lattice offset, world position, yaw (degrees) and class.
///
/// # Errors
/// The file cannot be written.
pub fn write_region_json(path: &Path, classified: &[Classified]) -> Result<(), FigureError> {
    let candidates: Vec<_> = classified
        .iter()
        .map(|c| {
            let p = c.candidate.world_from_mav.translation.vector;
            json!({
                "lattice": c.candidate.lattice,
                "xyz_m": [p.x, p.y, p.z],
                "yaw_deg": wrapped_deg(c.candidate.yaw_rad),
                "distance_m": c.candidate.distance_m,
                "class": class_name(c.class),
            })
        })
        .collect();
    let mut counts = serde_json::Map::new();
    for class in CLASSES {
        let n = classified.iter().filter(|c| c.class == class).count();
        counts.insert(class_name(class).to_owned(), json!(n));
    }
    let doc = json!({
        "format": "mavlaunch-launch-region/1",
        "frame": "world",
        "counts": counts,
        "candidates": candidates,
    });
    std::fs::write(path, doc.to_string()).map_err(|source| FigureError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests;
