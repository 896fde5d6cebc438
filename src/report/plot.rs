//! Images as SVG: the text stays text, so labels in any script (the seed's are
//! Japanese) are drawn by the viewer's fonts instead of being rasterised here with
//! a font that may lack the glyphs.

use std::fmt::Write;

pub(crate) const FONT: &str =
    "font-family=\"'Noto Sans CJK JP','Noto Sans JP','Hiragino Sans','Yu Gothic',sans-serif\"";

pub(crate) fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A confusion matrix heat map with class names and counts.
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
    for (i, row) in confusion.iter().enumerate() {
        let total: usize = row.iter().sum::<usize>().max(1);
        for (j, &v) in row.iter().enumerate() {
            let frac = v as f64 / total as f64;
            let shade = (255.0 - 200.0 * frac).round() as u8;
            let (x, y) = (left + j as f64 * cell, top + i as f64 * cell);
            let _ = writeln!(
                s,
                "<rect x=\"{x}\" y=\"{y}\" width=\"{cell}\" height=\"{cell}\" fill=\"rgb({shade},{shade},255)\" stroke=\"#888\"/>"
            );
            let color = if frac > 0.6 { "white" } else { "black" };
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
/// at the bottom of a range of 1.
pub(crate) fn nice_ticks(lo: f64, hi: f64, whole: bool) -> (f64, f64, f64) {
    let (mut lo, mut hi) = (lo, hi);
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
    ((lo / step).floor() * step, (hi / step).ceil() * step, step)
}

/// The ticks from `lo` to `hi`, `step` apart (both ends on the grid).
fn ticks(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let n = ((hi - lo) / step).round() as usize;
    (0..=n).map(|i| lo + step * i as f64).collect()
}

/// A tick's value with as many decimals as its step needs.
fn tick_label(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let v = if v.abs() < step * 1e-9 { 0.0 } else { v };
    format!("{v:.decimals$}")
}

/// The data's ranges (x0, x1, y0, y1), never empty.
fn extent(series: &[Series]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in series.iter().flat_map(|s| s.points.iter()) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if (x1 - x0).abs() < 1e-12 {
        x1 = x0 + 1.0;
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
    let path: Vec<String> = points
        .iter()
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
}
