//! Images as SVG: the text stays text, so labels in any script (the seed's are
//! Japanese) are drawn by the viewer's fonts instead of being rasterised here with
//! a font that may lack the glyphs. Charts have round ticks ([`nice_ticks`]);
//! a confusion matrix is shaded by the share of each true class, as an image
//! ([`confusion_svg`]) and as an HTML table ([`confusion_table_html`]).

use std::fmt::Write;

pub(crate) const FONT: &str =
    "font-family=\"'Noto Sans CJK JP','Noto Sans JP','Hiragino Sans','Yu Gothic',sans-serif\"";

pub(crate) fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The shade of a confusion cell that holds `frac` (0 … 1) of its true class:
/// a background from white (0) to dark blue (1), darker as `frac` grows, and
/// the text colour (black or white) that contrasts most with it.
pub(crate) fn shade(frac: f64) -> ([u8; 3], &'static str) {
    const DARK: [f64; 3] = [8.0, 48.0, 107.0];
    let frac = if frac.is_finite() {
        frac.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let rgb = DARK.map(|c| (255.0 - frac * (255.0 - c)).round() as u8);
    let l = luminance(rgb);
    // WCAG contrast ratios against white (luminance 1) and black (0).
    let text = if 1.05 / (l + 0.05) > (l + 0.05) / 0.05 {
        "white"
    } else {
        "black"
    };
    (rgb, text)
}

/// The relative luminance of an sRGB colour (WCAG 2).
fn luminance(rgb: [u8; 3]) -> f64 {
    let linear = |c: u8| {
        let c = f64::from(c) / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    let [r, g, b] = rgb.map(linear);
    0.2126 * r + 0.7152 * g + 0.0722 * b
}

/// Each row of `confusion` as fractions of its true class (a row of zeros
/// stays zeros).
fn row_fractions(confusion: &[Vec<usize>]) -> Vec<Vec<f64>> {
    confusion
        .iter()
        .map(|row| {
            let total = row.iter().sum::<usize>().max(1) as f64;
            row.iter().map(|&v| v as f64 / total).collect()
        })
        .collect()
}

/// The confusion matrix as an HTML table (rows: true class, columns:
/// predicted), each cell shaded by its share of the true class ([`shade`]):
/// the counts, or with `share` the shares in per cent.
pub fn confusion_table_html(labels: &[String], confusion: &[Vec<usize>], share: bool) -> String {
    let mut s = String::from("<table class=\"confusion\"><tr><th>true \\ predicted</th>");
    for l in labels {
        let _ = write!(s, "<th>{}</th>", escape(l));
    }
    s += "</tr>";
    for ((row, fracs), l) in confusion.iter().zip(row_fractions(confusion)).zip(labels) {
        let _ = write!(s, "<tr><td>{}</td>", escape(l));
        for (&v, frac) in row.iter().zip(fracs) {
            let ([r, g, b], text) = shade(frac);
            let shown = if share {
                format!("{:.1} %", 100.0 * frac)
            } else {
                v.to_string()
            };
            let _ = write!(
                s,
                "<td style=\"background:rgb({r},{g},{b});color:{text}\">{shown}</td>"
            );
        }
        s += "</tr>";
    }
    s + "</table>"
}

/// A confusion matrix heat map with class names and counts, each cell shaded
/// by its share of the true class ([`shade`]).
pub fn confusion_svg(labels: &[String], confusion: &[Vec<usize>], title: &str) -> String {
    let c = labels.len();
    let cell = 64.0;
    let left = 40.0 + 14.0 * labels.iter().map(|l| l.chars().count()).max().unwrap_or(4) as f64;
    let top = 90.0;
    let (w, h) = (left + cell * c as f64 + 30.0, top + cell * c as f64 + 60.0);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" {FONT} font-size=\"14\">\n"
    );
    let _ = writeln!(s, "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>");
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"24\" font-size=\"16\" font-weight=\"bold\">{}</text>",
        10,
        escape(title)
    );
    let _ = writeln!(s, "<text x=\"{}\" y=\"48\">predicted →</text>", left);
    for (i, (row, fracs)) in confusion.iter().zip(row_fractions(confusion)).enumerate() {
        for (j, (&v, frac)) in row.iter().zip(fracs).enumerate() {
            let ([r, g, b], color) = shade(frac);
            let (x, y) = (left + j as f64 * cell, top + i as f64 * cell);
            let _ = writeln!(
                s,
                "<rect x=\"{x}\" y=\"{y}\" width=\"{cell}\" height=\"{cell}\" fill=\"rgb({r},{g},{b})\" stroke=\"#888\"/>"
            );
            let _ = writeln!(
                s,
                "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\" fill=\"{color}\">{v}</text>",
                x + cell / 2.0,
                y + cell / 2.0 + 5.0
            );
        }
    }
    for (i, l) in labels.iter().enumerate() {
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text>",
            left - 8.0,
            top + i as f64 * cell + cell / 2.0 + 5.0,
            escape(l)
        );
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            left + i as f64 * cell + cell / 2.0,
            top - 10.0,
            escape(l)
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"10\" y=\"{}\">rows: true class</text>",
        top + c as f64 * cell + 30.0
    );
    s + "</svg>\n"
}

/// One line of a chart: a name, an SVG colour and (x, y) points.
pub struct Series<'a> {
    pub name: &'a str,
    pub color: &'a str,
    pub points: Vec<(f64, f64)>,
}

/// Line chart of one or more series over epochs.
pub fn line_chart_svg(title: &str, y_label: &str, x_label: &str, series: &[Series]) -> String {
    let (w, h, l, r, t, b) = (640.0, 400.0, 70.0, 20.0, 40.0, 50.0);
    let (x0, x1, y0, y1) = extent(series);
    // Round ticks (1, 2 or 5 × 10^k apart), the axes widened to them.
    let (x0, x1, x_step) = nice_ticks(x0, x1, true);
    let (y0, y1, y_step) = nice_ticks(y0, y1, false);
    let px = |x: f64| l + (x - x0) / (x1 - x0) * (w - l - r);
    let py = |y: f64| h - b - (y - y0) / (y1 - y0) * (h - t - b);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" {FONT} font-size=\"12\">\n"
    );
    let _ = writeln!(s, "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>");
    let _ = writeln!(
        s,
        "<text x=\"{l}\" y=\"24\" font-size=\"15\" font-weight=\"bold\">{}</text>",
        escape(title)
    );
    let _ = writeln!(
        s,
        "<line x1=\"{l}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"black\"/>",
        h - b,
        w - r,
        h - b
    );
    let _ = writeln!(
        s,
        "<line x1=\"{l}\" y1=\"{t}\" x2=\"{l}\" y2=\"{}\" stroke=\"black\"/>",
        h - b
    );
    for y in ticks(y0, y1, y_step) {
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text>",
            l - 6.0,
            py(y) + 4.0,
            tick_label(y, y_step)
        );
    }
    for x in ticks(x0, x1, x_step) {
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            px(x),
            h - b + 18.0,
            tick_label(x, x_step)
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
        (l + w - r) / 2.0,
        h - 10.0,
        escape(x_label)
    );
    let _ = writeln!(
        s,
        "<text x=\"16\" y=\"{}\" transform=\"rotate(-90 16 {})\" text-anchor=\"middle\">{}</text>",
        (t + h - b) / 2.0,
        (t + h - b) / 2.0,
        escape(y_label)
    );
    for (k, one) in series.iter().enumerate() {
        // The legend sits on the title line, right-aligned, clear of the data.
        let legend_x = w - r - 110.0 * (series.len() - k) as f64;
        draw_series(&mut s, one, legend_x, &|(x, y)| (px(x), py(y)));
    }
    s + "</svg>\n"
}

/// An axis from `lo` to `hi` widened to round ticks about five steps apart
/// (1, 2 or 5 × 10^k; whole steps for a `whole` axis such as epochs), and
/// the step. A constant series (`lo` = `hi`) is drawn around its value, not
/// at the bottom of a range of 1; a range that is not finite gives 0 … 1.
pub(crate) fn nice_ticks(lo: f64, hi: f64, whole: bool) -> (f64, f64, f64) {
    let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() && lo <= hi {
        (lo, hi)
    } else {
        (0.0, 1.0)
    };
    if (hi - lo).abs() <= 1e-12 * lo.abs().max(1e-300) {
        let pad = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        (lo, hi) = (lo - pad, hi + pad);
    }
    let raw = (hi - lo) / 5.0;
    let magnitude = 10f64.powf(raw.log10().floor());
    let mut step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * magnitude)
        .find(|s| *s >= raw * 0.999)
        .unwrap_or(10.0 * magnitude);
    if whole {
        step = step.max(1.0).round();
    }
    // A bound already on the grid (0.6 of steps of 0.2) stays where it is,
    // though 0.6 / 0.2 is 2.9999999999999996 in floating point.
    let grid = |v: f64, round: fn(f64) -> f64| {
        let k = v / step;
        let near = k.round();
        if (k - near).abs() < 1e-9 {
            near
        } else {
            round(k)
        }
    };
    (
        grid(lo, f64::floor) * step,
        grid(hi, f64::ceil) * step,
        step,
    )
}

/// The ticks from `lo` to `hi` (both on the grid), each a whole multiple of
/// `step`.
fn ticks(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let (first, last) = ((lo / step).round(), (hi / step).round());
    if !(first.is_finite() && last.is_finite()) || last - first > 1000.0 {
        return Vec::new();
    }
    (first as i64..=last as i64)
        .map(|k| k as f64 * step)
        .collect()
}

/// A tick's value with as many decimals as its step needs.
fn tick_label(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let v = if v.abs() < step * 1e-9 { 0.0 } else { v };
    format!("{v:.decimals$}")
}

/// The ranges (x0, x1, y0, y1) of the data's finite points; 0 … 1 where
/// there are none. A range may be one value ([`nice_ticks`] widens it).
fn extent(series: &[Series]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in series.iter().flat_map(|s| s.points.iter()) {
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    (x0, x1, y0, y1)
}

/// One series' line (through `to_px`) and its legend entry at `legend_x`.
fn draw_series(
    s: &mut String,
    series: &Series,
    legend_x: f64,
    to_px: &dyn Fn((f64, f64)) -> (f64, f64),
) {
    let Series {
        name,
        color,
        points,
    } = series;
    // A point that is not a number (a NaN loss) is left out, not drawn as
    // an attribute the viewer cannot read.
    let path: Vec<String> = points
        .iter()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|&p| {
            let (x, y) = to_px(p);
            format!("{x:.1},{y:.1}")
        })
        .collect();
    if !path.is_empty() {
        let _ = writeln!(
            s,
            "<polyline fill=\"none\" stroke=\"{color}\" stroke-width=\"2\" points=\"{}\"/>",
            path.join(" ")
        );
    }
    let _ = writeln!(
        s,
        "<rect x=\"{legend_x}\" y=\"16\" width=\"14\" height=\"4\" fill=\"{color}\"/>"
    );
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"22\">{}</text>",
        legend_x + 20.0,
        escape(name)
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_a_constant_is_drawn_around_its_value() {
        // Accuracies 97.486 … 99.2: ticks 0.5 apart, no 97.486 on the axis.
        let (lo, hi, step) = nice_ticks(97.486, 99.2, false);
        assert_eq!((lo, hi, step), (97.0, 99.5, 0.5));
        assert_eq!(tick_label(97.5, step), "97.5");
        // A constant learning rate of 0.001: around 0.001, not 0.001 … 1.001.
        let (lo, hi, step) = nice_ticks(0.001, 0.001, false);
        assert!(lo < 0.001 && hi > 0.001 && hi - lo < 0.001, "{lo} {hi}");
        assert_eq!(tick_label(0.001, step), "0.00100");
        // Epochs: whole steps.
        let (lo, hi, step) = nice_ticks(1.0, 7.0, true);
        assert_eq!((lo, hi, step), (0.0, 8.0, 2.0));
        assert_eq!(tick_label(4.0, step), "4");
        assert_eq!(ticks(0.0, 8.0, 2.0), [0.0, 2.0, 4.0, 6.0, 8.0]);
    }

    /// Whether `step` is 1, 2 or 5 × 10^k.
    fn is_one_two_five(step: f64) -> bool {
        let m = step / 10f64.powf(step.log10().floor());
        [1.0, 2.0, 5.0, 10.0].iter().any(|r| (m - r).abs() < 1e-9)
    }

    #[test]
    fn ticks_are_round_and_cover_the_data_for_any_range() {
        let ranges = [
            (0.0, 1.0, false),
            (0.137, 0.912, false),
            (0.014, 4.701, false),
            (0.226, 0.998, false),
            (2e-4, 1e-3, false),
            (-3.7, 12.2, false),
            (-0.05, -0.01, false),
            (97.486, 99.2, false),
            (1234.0, 98765.0, false),
            (0.5, 0.5000001, false),
            (1.0, 67.0, true),
            (1.0, 2.0, true),
            (3.0, 1000.0, true),
            (60.0, 100.0, true),
        ];
        for (lo, hi, whole) in ranges {
            let (a, b, step) = nice_ticks(lo, hi, whole);
            let at = format!("{lo} … {hi}: axis {a} … {b}, step {step}");
            assert!(is_one_two_five(step), "{at}");
            if whole {
                assert!(step >= 1.0 && step.fract() == 0.0, "{at}");
            }
            let eps = step * 1e-9;
            assert!(
                a <= lo + eps && b >= hi - eps,
                "the axis covers the data: {at}"
            );
            let t = ticks(a, b, step);
            // Two ticks for two epochs; otherwise three to eight.
            let fewest = if whole { 2 } else { 3 };
            assert!((fewest..=8).contains(&t.len()), "{} ticks: {at}", t.len());
            for v in &t {
                let k = v / step;
                assert!((k - k.round()).abs() < 1e-6, "{v} is off the grid: {at}");
                // The label is the round value itself: 0.6, not 0.6000000000000001.
                let label = tick_label(*v, step);
                assert!(label.len() <= 12, "{label}: {at}");
                let back: f64 = label.parse().unwrap();
                assert!((back - v).abs() < step * 1e-6, "{label} for {v}: {at}");
            }
            assert!(
                t.first().unwrap() - a < eps && b - t.last().unwrap() < eps,
                "{at}"
            );
        }
        // The labels of a grid a tenth apart have one decimal.
        let (a, b, step) = nice_ticks(0.137, 0.912, false);
        let labels: Vec<String> = ticks(a, b, step)
            .iter()
            .map(|v| tick_label(*v, step))
            .collect();
        assert_eq!(labels, ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
    }

    #[test]
    fn a_constant_series_gets_a_finite_axis_around_its_value() {
        for v in [0.5, 0.0, -3.0, 1e-3, 250.0, 1e6, 1e-9] {
            let (lo, hi, step) = nice_ticks(v, v, false);
            let at = format!("{v}: axis {lo} … {hi}, step {step}");
            assert!(lo.is_finite() && hi.is_finite() && step > 0.0, "{at}");
            assert!(lo < v && v < hi, "{at}");
            // Around the value: not a range of 1 above it, and at most 30 % of
            // it wide (-1 … 1 for a constant 0).
            let width = hi - lo;
            assert!(width <= if v == 0.0 { 2.0 } else { 0.3 * v.abs() }, "{at}");
            assert!(((lo + hi) / 2.0 - v).abs() <= width / 4.0, "{at}");
            assert!(ticks(lo, hi, step).len() >= 3, "{at}");
        }
        // Nothing to go by (no finite value) still gives an axis.
        let (lo, hi, _) = nice_ticks(f64::NAN, f64::INFINITY, false);
        assert_eq!((lo, hi), (0.0, 1.0));
        // A constant loss of 0.5 over five epochs: ticks 0.44 … 0.56 and a
        // flat line in the middle of the plot, not at the bottom of 0.5 … 1.5.
        let svg = line_chart_svg(
            "loss",
            "cross-entropy",
            "epoch",
            &[Series {
                name: "train_loss",
                color: "#1f77b4",
                points: (1..=5).map(|e| (f64::from(e), 0.5)).collect(),
            }],
        );
        let y_labels: Vec<f64> = svg
            .lines()
            .filter(|l| l.contains("text-anchor=\"end\""))
            .map(|l| {
                l.split('>')
                    .nth(1)
                    .unwrap()
                    .trim_end_matches("</text")
                    .parse()
                    .unwrap()
            })
            .collect();
        assert!(y_labels.len() >= 3, "{svg}");
        assert!(
            y_labels.iter().all(|y| (0.4..=0.6).contains(y)),
            "{y_labels:?}"
        );
        let line = svg.lines().find(|l| l.starts_with("<polyline")).unwrap();
        let points = line
            .split("points=\"")
            .nth(1)
            .unwrap()
            .trim_end_matches("\"/>");
        for p in points.split(' ') {
            let y: f64 = p.split(',').nth(1).unwrap().parse().unwrap();
            assert_eq!(y, (400.0 - 50.0 + 40.0) / 2.0, "{line}");
        }
    }

    /// The (background, text colour) pairs of a rendering, in order: SVG
    /// `fill="rgb(…)"` rectangles and the `fill` of the text after each, or
    /// HTML `background:rgb(…);color:…` cells.
    fn cells(text: &str, svg: bool) -> Vec<([u8; 3], String)> {
        let key = if svg {
            "fill=\"rgb("
        } else {
            "background:rgb("
        };
        text.split(key)
            .skip(1)
            .map(|rest| {
                let (rgb, after) = rest.split_once(')').unwrap();
                let rgb: Vec<u8> = rgb.split(',').map(|c| c.parse().unwrap()).collect();
                let colour_key = if svg { "fill=\"" } else { "color:" };
                let colour = after.split(colour_key).nth(1).unwrap();
                let colour = colour.split(['"', ';']).next().unwrap().to_string();
                ([rgb[0], rgb[1], rgb[2]], colour)
            })
            .collect()
    }

    fn contrast(a: [u8; 3], text: &str) -> f64 {
        let (la, lb) = (luminance(a), if text == "white" { 1.0 } else { 0.0 });
        (la.max(lb) + 0.05) / (la.min(lb) + 0.05)
    }

    #[test]
    fn the_confusion_matrix_is_shaded_by_the_share_of_each_true_class() {
        // Darker as the share grows, and the text always readable on it
        // (WCAG AA: a contrast of at least 4.5).
        let shades: Vec<([u8; 3], &str)> = (0..=20).map(|k| shade(f64::from(k) / 20.0)).collect();
        assert_eq!(shades[0], ([255, 255, 255], "black"));
        assert_eq!(shades[20].1, "white");
        for w in shades.windows(2) {
            assert!(luminance(w[1].0) < luminance(w[0].0), "{w:?}");
        }
        for (rgb, text) in &shades {
            assert!(contrast(*rgb, text) >= 4.5, "{rgb:?} {text}");
        }
        let labels: Vec<String> = ["eat", "read", "<work>"].map(String::from).to_vec();
        let confusion = vec![vec![8, 2, 0], vec![1, 5, 4], vec![0, 0, 10]];
        let fracs: Vec<f64> = row_fractions(&confusion).concat();
        for (what, text, svg) in [
            ("svg", confusion_svg(&labels, &confusion, "test"), true),
            (
                "counts",
                confusion_table_html(&labels, &confusion, false),
                false,
            ),
            (
                "shares",
                confusion_table_html(&labels, &confusion, true),
                false,
            ),
        ] {
            let got = cells(&text, svg);
            assert_eq!(got.len(), 9, "{what}: {text}");
            for (i, (a, ta)) in got.iter().enumerate() {
                assert!(contrast(*a, ta) >= 4.5, "{what}: cell {i}");
                for (j, (b, _)) in got.iter().enumerate() {
                    if fracs[i] > fracs[j] {
                        assert!(luminance(*a) < luminance(*b), "{what}: cells {i}, {j}");
                    } else if fracs[i] == fracs[j] {
                        assert_eq!(a, b, "{what}: cells {i}, {j}");
                    }
                }
            }
            // The full row's cell is the darkest, with white text; an empty one white.
            assert_eq!(got[8].1, "white", "{what}");
            assert_eq!(got[2], ([255, 255, 255], "black".to_string()), "{what}");
            assert!(
                text.contains("&lt;work&gt;") && !text.contains("<work>"),
                "{what}"
            );
        }
        let counts = confusion_table_html(&labels, &confusion, false);
        assert!(counts.contains(">10</td>") && counts.contains("<th>true \\ predicted</th>"));
        let shares = confusion_table_html(&labels, &confusion, true);
        assert!(shares.contains(">80.0 %</td>") && shares.contains(">100.0 %</td>"));
    }
}
