//! PNG plots (plotters): latency vs percentile, log scales, one line per transport and one PNG per
//! payload; the same for the pd_loop rows' period error.

use std::path::Path;

use plotters::prelude::*;
use serde_json::Value;

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// The system TTF fonts tried, in order, for the plots' text.
pub const FONT_CANDIDATES: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a system TTF font for text (plotters' ab_glyph backend has none built in).
pub fn font() -> bool {
    static OK: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *OK.get_or_init(|| {
        for c in FONT_CANDIDATES {
            if let Ok(b) = std::fs::read(c) {
                let b: &'static [u8] = Box::leak(b.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, b).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// `x = −log10(1 − q)`: 0 → 0 %, 1 → 90 %, 2 → 99 %, 3 → 99.9 %.
fn x_of(q: f64) -> f64 {
    -(1.0 - q).log10()
}

fn pct_label(x: f64) -> String {
    let q = 100.0 * (1.0 - 10f64.powf(-x));
    if q < 99.0 {
        format!("{q:.0}%")
    } else {
        let s = format!("{q:.4}");
        format!("{}%", s.trim_end_matches('0').trim_end_matches('.'))
    }
}

/// One latency-vs-percentile chart; `lines` = (name, [[q, ns]…]). Returns false when nothing drawn.
fn chart(path: &Path, title: &str, y_desc: &str, lines: &[(String, Vec<[f64; 2]>)]) -> Result<bool, Box<dyn std::error::Error>> {
    let pts: Vec<(String, Vec<(f64, f64)>)> = lines
        .iter()
        .map(|(n, q)| (n.clone(), q.iter().filter(|p| p[0] < 1.0 && p[1] > 0.0).map(|p| (x_of(p[0]), p[1] / 1e3)).collect::<Vec<_>>()))
        .filter(|(_, p)| !p.is_empty())
        .collect();
    if pts.is_empty() {
        return Ok(false);
    }
    let ymin = pts.iter().flat_map(|(_, p)| p.iter().map(|x| x.1)).fold(f64::INFINITY, f64::min).max(1e-3) * 0.7;
    let ymax = pts.iter().flat_map(|(_, p)| p.iter().map(|x| x.1)).fold(0.0, f64::max) * 1.5;
    let xmax = pts.iter().flat_map(|(_, p)| p.iter().map(|x| x.0)).fold(0.0, f64::max).max(1.0);
    let root = BitMapBackend::new(path, (960, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut c = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(0f64..xmax, (ymin..ymax).log_scale())?;
    c.configure_mesh()
        .x_desc("percentile")
        .y_desc(y_desc)
        .x_labels(6)
        .x_label_formatter(&|x| pct_label(*x))
        .y_label_formatter(&|y| if *y < 10.0 { format!("{y:.2}") } else { format!("{y:.0}") })
        .draw()?;
    for (i, (name, p)) in pts.iter().enumerate() {
        let col = COLORS[i % COLORS.len()];
        c.draw_series(LineSeries::new(p.iter().copied(), col.stroke_width(2)))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    c.configure_series_labels().position(SeriesLabelPosition::UpperLeft).background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(true)
}

/// What [`write_plots`] drew, and what it could not draw and why.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Plots {
    /// PNG file names written (relative to the output folder).
    pub written: Vec<String>,
    /// One line per plot (or set of plots) not drawn, with the reason.
    pub not_drawn: Vec<String>,
}

/// Why no plot can be drawn without a font.
pub fn no_font_reason() -> String {
    format!(
        "no PNG plots drawn: no TTF font to label them with (looked for {}; `apt-get install fonts-dejavu-core` brings DejaVuSans)",
        FONT_CANDIDATES.join(", ")
    )
}

/// Writes the PNGs for what `details` holds; says which it wrote and which it could not (printed too).
pub fn write_plots(out: &Path, doc: &Value, details: &Value) -> Plots {
    let mut plots = Plots::default();
    if !font() {
        let why = no_font_reason();
        eprintln!("rt-bench: {why}");
        plots.not_drawn.push(why);
        return plots;
    }
    let fail = |name: &str, e: &dyn std::fmt::Display| {
        let why = format!("{name} not drawn: {e}");
        eprintln!("rt-bench: {why}");
        why
    };
    let cases = &details["ipc"]["cases"];
    for p in ["joint_targets", "frame_pair"] {
        let bytes =
            doc["ipc"].as_array().and_then(|r| r.iter().find(|r| r["payload"] == p)).map(|r| r["bytes"].to_string()).unwrap_or_default();
        let lines: Vec<(String, Vec<[f64; 2]>)> = ["iceoryx2", "iceoryx2_event", "uds", "tcp", "crossbeam"]
            .iter()
            .filter_map(|t| {
                let q: Vec<[f64; 2]> = serde_json::from_value(cases[format!("{t}/{p}")]["quantiles"].clone()).ok()?;
                Some((t.to_string(), q))
            })
            .collect();
        let name = format!("ipc_{p}.png");
        match chart(&out.join(&name), &format!("One-way latency, {p} ({bytes} B)"), "latency (µs)", &lines) {
            Ok(true) => plots.written.push(name),
            Ok(false) => plots.not_drawn.push(format!(
                "{name} not drawn: no {p} latency quantiles in details.json (the ipc section did not run or measured nothing)"
            )),
            Err(e) => plots.not_drawn.push(fail(&name, &e)),
        }
    }
    if let Some(rows) = details["pd_loop"]["rows"].as_object() {
        let lines: Vec<(String, Vec<[f64; 2]>)> = rows
            .iter()
            .filter(|(k, _)| k.contains('/'))
            .filter_map(|(k, v)| Some((k.replace('/', " "), serde_json::from_value::<Vec<[f64; 2]>>(v["quantiles"].clone()).ok()?)))
            .collect();
        let name = "pd_loop.png".to_string();
        match chart(&out.join(&name), "PD loop period error at 200 Hz (timing sched load)", "|actual − nominal period| (µs)", &lines) {
            Ok(true) => plots.written.push(name),
            Ok(false) => plots.not_drawn.push(format!("{name} not drawn: no pd_loop row measured a period error")),
            Err(e) => plots.not_drawn.push(fail(&name, &e)),
        }
    }
    plots
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_labels() {
        assert_eq!(pct_label(0.0), "0%");
        assert_eq!(pct_label(1.0), "90%");
        assert_eq!(pct_label(2.0), "99%");
        assert_eq!(pct_label(3.0), "99.9%");
    }
}
