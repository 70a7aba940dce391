//! [`super::Scene::Buildings`]: a street of building facades under a cloudy sky.

use super::dice::Dice;
use super::noise::Fbm;
use super::raster::{Drawing, Grain, Paint, Shape, render_field};
use super::{MAX_FIELD_FREQUENCY, SUPERSAMPLING, layout_unit};
use crate::image::Image;

/// One depth layer of buildings. Fractions are of the ground-line height (tops) or of
/// the image width (widths); window sizes are in layout units (pixels at 256x256).
struct Layer {
    top: (f64, f64),
    width: (f64, f64),
    window: (f64, f64),
    grey: (f64, f64),
    /// Whether the layer gets doors at street level.
    doors: bool,
}

/// Far (hazy, light, small windows), middle and near layers, drawn in that order.
const LAYERS: [Layer; 3] = [
    Layer {
        top: (0.04, 0.3),
        width: (0.07, 0.16),
        window: (2.0, 3.5),
        grey: (125.0, 170.0),
        doors: false,
    },
    Layer {
        top: (0.18, 0.48),
        width: (0.12, 0.26),
        window: (3.5, 7.0),
        grey: (80.0, 180.0),
        doors: true,
    },
    Layer {
        top: (0.42, 0.68),
        width: (0.2, 0.4),
        window: (7.0, 13.0),
        grey: (55.0, 200.0),
        doors: true,
    },
];

/// Relative amplitude of the weathering/lighting shade over the finished street.
const SHADE: f64 = 0.08;
/// Standard deviation of the surface grain, grey levels: enough that no wall or sky
/// patch is perfectly flat, small against the structure.
const GRAIN_STD: f64 = 4.0;

/// Renders the scene.
pub(super) fn render(dim: (usize, usize), dice: &mut Dice) -> Image {
    let (rows, cols) = dim;
    let (h, w) = (rows as f64, cols as f64);
    let unit = layout_unit(dim);
    let ground = h * dice.uniform(0.86, 0.92);

    let clouds = Fbm::band_limited(1.0 / (70.0 * unit), 6, MAX_FIELD_FREQUENCY, dice.seed());
    let sky_top = dice.uniform(130.0, 160.0);
    let sky_low = dice.uniform(195.0, 225.0);
    let mut img = render_field(dim, 1, |x, y| {
        let t = (y / ground).clamp(0.0, 1.0);
        sky_top + (sky_low - sky_top) * t + 30.0 * clouds.at(x, y)
    });

    let mut d = Drawing::new();
    for layer in &LAYERS {
        let mut x = -dice.uniform(0.0, 0.08) * w;
        while x < w {
            let bw = dice.uniform(layer.width.0, layer.width.1) * w;
            let top = dice.uniform(layer.top.0, layer.top.1) * ground;
            let grey = dice.uniform(layer.grey.0, layer.grey.1);
            let win = dice.uniform(layer.window.0, layer.window.1) * unit;
            building(
                &mut d,
                dice,
                (x, x + bw),
                top,
                ground,
                win,
                grey,
                layer.doors,
                unit,
            );
            // mostly adjacent or slightly overlapping; sometimes a gap of sky
            let gap = if dice.chance(0.2) {
                dice.uniform(0.02, 0.08) * w
            } else {
                dice.uniform(-0.03, 0.01) * w
            };
            x += (bw + gap).max(0.03 * w);
        }
    }
    street(&mut d, dice, (h, w), ground, unit);
    d.paint_over(&mut img, SUPERSAMPLING);

    Grain::new(unit, SHADE, GRAIN_STD, dice).apply(&mut img);
    img
}

/// Keeps paint away from black and white so the grain is never clipped flat.
fn clamp_grey(v: f64) -> f64 {
    v.clamp(18.0, 240.0)
}

/// One building: facade, roof, optional perspective side wall, windows, ledges, doors.
#[allow(clippy::too_many_arguments)]
fn building(
    d: &mut Drawing,
    dice: &mut Dice,
    (x0, x1): (f64, f64),
    top: f64,
    ground: f64,
    win: f64,
    grey: f64,
    doors: bool,
    unit: f64,
) {
    let bw = x1 - x0;
    let cx = 0.5 * (x0 + x1);
    // facade with a gentle shading ramp (light from one side)
    let shade_x = dice.uniform(-12.0, 12.0) / bw.max(1.0);
    let shade_y = dice.uniform(-8.0, 8.0) / (ground - top).max(1.0);
    d.push(
        Shape::Rect {
            x0,
            y0: top,
            x1,
            y1: ground,
        },
        Paint::ramp(grey, shade_x, shade_y, cx, top),
    );

    // roof
    let trim = clamp_grey(grey + dice.uniform(-45.0, 45.0));
    match dice.int(0, 3) {
        0 => {
            let ph = dice.uniform(1.5, 4.0) * unit;
            let over = dice.uniform(0.5, 2.0) * unit;
            d.push(
                Shape::Rect {
                    x0: x0 - over,
                    y0: top - ph,
                    x1: x1 + over,
                    y1: top + 0.5 * ph,
                },
                Paint::flat(trim),
            );
        }
        1 => {
            let rise = bw * dice.uniform(0.18, 0.42);
            let over = dice.uniform(0.5, 3.0) * unit;
            let roof = clamp_grey(grey * dice.uniform(0.45, 0.75));
            d.push(
                Shape::Polygon(vec![
                    (x0 - over, top + 0.5),
                    (cx, top - rise),
                    (x1 + over, top + 0.5),
                ]),
                Paint::ramp(roof, 0.0, 10.0 / rise.max(1.0), cx, top - rise),
            );
            // a round attic window in the gable
            let r = (0.18 * rise).min(0.12 * bw);
            if r > 1.5 {
                d.push(
                    Shape::Ellipse {
                        cx,
                        cy: top - 0.38 * rise,
                        rx: r,
                        ry: r,
                        cos: 1.0,
                        sin: 0.0,
                    },
                    Paint::flat(dice.uniform(22.0, 60.0)),
                );
            }
        }
        2 => {
            let sw = bw * dice.uniform(0.3, 0.6);
            let sh = bw * dice.uniform(0.08, 0.2);
            let sx = x0 + dice.uniform(0.0, bw - sw);
            d.push(
                Shape::Rect {
                    x0: sx,
                    y0: top - sh,
                    x1: sx + sw,
                    y1: top + 0.5,
                },
                Paint::flat(trim),
            );
        }
        _ => {
            let ax = x0 + dice.uniform(0.2, 0.8) * bw;
            let ah = dice.uniform(0.15, 0.5) * (ground - top).min(top.max(4.0 * unit));
            let hw = dice.uniform(0.4, 0.9) * unit;
            d.push(
                Shape::stroke(ax, top, ax, top - ah, hw),
                Paint::flat(dice.uniform(25.0, 60.0)),
            );
            d.push(
                Shape::stroke(
                    ax - 3.0 * hw - 2.0 * unit,
                    top - 0.7 * ah,
                    ax + 3.0 * hw + 2.0 * unit,
                    top - 0.7 * ah,
                    0.6 * hw,
                ),
                Paint::flat(dice.uniform(25.0, 60.0)),
            );
        }
    }

    // window grid
    let ww = win * dice.uniform(0.85, 1.15);
    let wh = ww * dice.uniform(1.0, 1.8);
    let pitch_x = ww * dice.uniform(1.5, 2.3);
    let pitch_y = wh * dice.uniform(1.4, 1.9);
    let margin = 0.6 * ww;
    let n_cols = ((bw - 2.0 * margin - ww) / pitch_x).floor().max(0.0) as usize + 1;
    let used = (n_cols - 1) as f64 * pitch_x + ww;
    let left = x0 + 0.5 * (bw - used);
    let first_row = top + dice.uniform(0.5, 1.0) * wh;
    let street_zone = if doors { 1.5 * wh } else { 0.3 * wh };
    let n_rows = ((ground - street_zone - first_row - wh) / pitch_y)
        .floor()
        .max(-1.0)
        + 1.0;
    let n_rows = n_rows as usize;
    let framed = ww >= 3.0 && dice.chance(0.7);
    let frame_w = (0.12 * ww).max(0.5);
    let frame_v = clamp_grey(grey + if dice.chance(0.5) { 45.0 } else { -40.0 });
    let mullions = if ww >= 4.0 { dice.int(0, 3) } else { 0 };
    let sills = dice.chance(0.5);
    let ledges = dice.chance(0.45);
    let lit_p = dice.uniform(0.05, 0.25);
    let glass_dark = dice.uniform(25.0, 60.0);

    if ledges && n_rows > 0 {
        let th = (0.15 * pitch_y).max(0.8 * unit);
        for r in 0..n_rows {
            let y = first_row + r as f64 * pitch_y - 0.5 * (pitch_y - wh);
            d.push(
                Shape::Rect {
                    x0,
                    y0: y - th,
                    x1,
                    y1: y,
                },
                Paint::flat(clamp_grey(grey + 25.0)),
            );
        }
    }
    for r in 0..n_rows {
        let wy = first_row + r as f64 * pitch_y;
        for c in 0..n_cols {
            let wx = left + c as f64 * pitch_x;
            if framed {
                d.push(
                    Shape::Rect {
                        x0: wx - frame_w,
                        y0: wy - frame_w,
                        x1: wx + ww + frame_w,
                        y1: wy + wh + frame_w,
                    },
                    Paint::flat(frame_v),
                );
            }
            let glass = if dice.chance(lit_p) {
                dice.uniform(195.0, 240.0)
            } else if dice.chance(0.3) {
                dice.uniform(85.0, 140.0)
            } else {
                clamp_grey(glass_dark + dice.uniform(-10.0, 10.0))
            };
            d.push(
                Shape::Rect {
                    x0: wx,
                    y0: wy,
                    x1: wx + ww,
                    y1: wy + wh,
                },
                Paint::ramp(glass, 0.0, dice.uniform(-25.0, 25.0) / wh, wx, wy),
            );
            let mw = 0.5 * frame_w;
            if mullions == 1 || mullions == 2 {
                let mx = wx + 0.5 * ww;
                d.push(
                    Shape::Rect {
                        x0: mx - mw,
                        y0: wy,
                        x1: mx + mw,
                        y1: wy + wh,
                    },
                    Paint::flat(frame_v),
                );
            }
            if mullions >= 2 {
                let my = wy + 0.38 * wh;
                d.push(
                    Shape::Rect {
                        x0: wx,
                        y0: my - mw,
                        x1: wx + ww,
                        y1: my + mw,
                    },
                    Paint::flat(frame_v),
                );
            }
            if sills {
                let sh = (0.12 * wh).max(0.6 * unit);
                d.push(
                    Shape::Rect {
                        x0: wx - 2.0 * frame_w,
                        y0: wy + wh + frame_w,
                        x1: wx + ww + 2.0 * frame_w,
                        y1: wy + wh + frame_w + sh,
                    },
                    Paint::flat(clamp_grey(grey + 50.0)),
                );
            }
        }
    }

    if doors && n_cols > 0 {
        let dw = 1.4 * ww;
        let dh = (1.6 * wh).min(0.9 * (ground - top));
        let c = dice.int(0, n_cols - 1);
        let dx = left + c as f64 * pitch_x + 0.5 * ww - 0.5 * dw;
        d.push(
            Shape::Rect {
                x0: dx - frame_w,
                y0: ground - dh - frame_w,
                x1: dx + dw + frame_w,
                y1: ground,
            },
            Paint::flat(frame_v),
        );
        d.push(
            Shape::Rect {
                x0: dx,
                y0: ground - dh,
                x1: dx + dw,
                y1: ground,
            },
            Paint::flat(dice.uniform(20.0, 70.0)),
        );
    }

    // a side wall seen in perspective, with slanted windows
    if dice.chance(0.35) {
        let depth = bw * dice.uniform(0.15, 0.3);
        let slope = dice.uniform(0.1, 0.35);
        let side = clamp_grey(grey * dice.uniform(0.55, 0.8));
        d.push(
            Shape::Polygon(vec![
                (x1, top),
                (x1 + depth, top + depth * slope),
                (x1 + depth, ground),
                (x1, ground),
            ]),
            Paint::ramp(side, -6.0 / depth.max(1.0), 0.0, x1, top),
        );
        let n_side = ((depth - 0.6 * ww) / pitch_x).floor().max(0.0) as usize;
        let sw = ww * 0.7;
        for r in 0..n_rows {
            let wy = first_row + r as f64 * pitch_y;
            for c in 0..n_side {
                let u0 = 0.5 * ww + c as f64 * pitch_x * 0.8;
                let u1 = u0 + sw;
                if u1 > depth {
                    break;
                }
                d.push(
                    Shape::Polygon(vec![
                        (x1 + u0, wy + u0 * slope),
                        (x1 + u1, wy + u1 * slope),
                        (x1 + u1, wy + wh + u1 * slope),
                        (x1 + u0, wy + wh + u0 * slope),
                    ]),
                    Paint::flat(clamp_grey(glass_dark * 0.8 + dice.uniform(0.0, 20.0))),
                );
            }
        }
    }
}

/// The street in front: road with lane markings, kerb, paving joints, a fence of bars
/// and lamp posts.
fn street(d: &mut Drawing, dice: &mut Dice, (h, w): (f64, f64), ground: f64, unit: f64) {
    let road = dice.uniform(60.0, 95.0);
    d.push(
        Shape::Rect {
            x0: -1.0,
            y0: ground,
            x1: w + 1.0,
            y1: h + 1.0,
        },
        Paint::ramp(road, 0.0, 25.0 / (h - ground).max(1.0), 0.0, ground),
    );
    // pavement joints between the ground line and the kerb
    let kerb = ground + 0.35 * (h - ground);
    let joint = dice.uniform(6.0, 11.0) * unit;
    let mut x = dice.uniform(0.0, joint);
    while x < w {
        d.push(
            Shape::stroke(
                x,
                ground,
                x - 0.4 * (x - 0.5 * w) * 0.1,
                kerb,
                0.35 * unit.max(1.0),
            ),
            Paint::flat(road - 25.0),
        );
        x += joint;
    }
    d.push(
        Shape::Rect {
            x0: -1.0,
            y0: kerb,
            x1: w + 1.0,
            y1: kerb + 1.5 * unit.max(1.0),
        },
        Paint::flat(dice.uniform(160.0, 200.0)),
    );
    // lane dashes
    let lane_y = kerb + 0.55 * (h - kerb);
    let dash = dice.uniform(8.0, 16.0) * unit;
    let mut x = -dice.uniform(0.0, dash);
    while x < w {
        d.push(
            Shape::Rect {
                x0: x,
                y0: lane_y - 0.8 * unit,
                x1: x + dash,
                y1: lane_y + 0.8 * unit,
            },
            Paint::flat(dice.uniform(205.0, 235.0)),
        );
        x += dash * dice.uniform(1.6, 2.2);
    }
    // a fence of vertical bars along the pavement
    if dice.chance(0.7) {
        let fh = dice.uniform(0.05, 0.1) * h;
        let pitch = dice.uniform(3.5, 7.0) * unit;
        let hw = dice.uniform(0.35, 0.7) * unit.max(0.8);
        let v = if dice.chance(0.5) {
            dice.uniform(20.0, 50.0)
        } else {
            dice.uniform(190.0, 230.0)
        };
        let (fx0, fx1) = (dice.uniform(0.0, 0.3) * w, dice.uniform(0.6, 1.0) * w);
        let mut x = fx0;
        while x < fx1 {
            d.push(Shape::stroke(x, ground - fh, x, ground + 1.0, hw), Paint::flat(v));
            x += pitch;
        }
        for t in [0.15, 0.75] {
            let y = ground - fh + t * fh;
            d.push(Shape::stroke(fx0, y, fx1, y, hw), Paint::flat(v));
        }
    }
    // lamp posts
    for _ in 0..dice.int(1, 3) {
        let px = dice.uniform(0.05, 0.95) * w;
        let ph = dice.uniform(0.2, 0.35) * h;
        let hw = dice.uniform(0.6, 1.2) * unit;
        let v = dice.uniform(25.0, 55.0);
        let arm = dice.uniform(4.0, 9.0) * unit * if dice.chance(0.5) { 1.0 } else { -1.0 };
        d.push(Shape::stroke(px, kerb, px, kerb - ph, hw), Paint::flat(v));
        d.push(
            Shape::stroke(px, kerb - ph, px + arm, kerb - ph, 0.8 * hw),
            Paint::flat(v),
        );
        d.push(
            Shape::Ellipse {
                cx: px + arm,
                cy: kerb - ph + 1.5 * hw,
                rx: 2.5 * hw,
                ry: 1.5 * hw,
                cos: 1.0,
                sin: 0.0,
            },
            Paint::flat(dice.uniform(200.0, 245.0)),
        );
    }
}
