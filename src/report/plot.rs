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
    // Small ranges (a learning rate) in scientific notation, so that the
    // ticks do not all read 0.001.
    let tick = |y: f64| {
        if (y1 - y0) < 0.01 {
            format!("{y:.2e}")
        } else {
            format!("{y:.3}")
        }
    };
    for i in 0..=4 {
        let y = y0 + (y1 - y0) * i as f64 / 4.0;
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text>",
            l - 6.0,
            py(y) + 4.0,
            tick(y)
        );
        let x = x0 + (x1 - x0) * i as f64 / 4.0;
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{x:.0}</text>",
            px(x),
            h - b + 18.0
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
    if (y1 - y0).abs() < 1e-12 {
        y1 = y0 + 1.0;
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
