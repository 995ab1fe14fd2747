//! The validation report: a text table per case, a CSV, a Markdown report and a PNG plot of
//! error against wall time (log-log, one series per case and variant). Files are written to a
//! temporary name, synced and renamed, so a report is whole or absent.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{CaseResult, ValidateError, observed_order};

/// DejaVu Sans (Bitstream Vera licence, `font/LICENSE-DejaVu.txt`), bundled so the plot needs
/// no system font library.
const FONT: &[u8] = include_bytes!("font/DejaVuSans.ttf");

fn format_number(value: f64) -> String {
    if value.is_nan() {
        "NaN".to_owned()
    } else if value == f64::INFINITY {
        "–".to_owned()
    } else if value == 0.0 {
        "0".to_owned()
    } else if value.abs() >= 1e-2 && value.abs() < 1e4 {
        format!("{value:.4}")
    } else {
        format!("{value:.3e}")
    }
}

fn order_text(results: &[CaseResult], result: &CaseResult) -> String {
    observed_order(results, result).map_or_else(|| "–".to_owned(), |p| format!("{p:.2}"))
}

fn status(result: &CaseResult) -> String {
    match &result.failure {
        Some(failure) => format!("FAILED ({failure})"),
        None if result.bound == f64::INFINITY => "reported".to_owned(),
        None if result.passes() => "ok".to_owned(),
        None => "over bound".to_owned(),
    }
}

/// Cases in the order they first appear.
fn case_names(results: &[CaseResult]) -> Vec<&'static str> {
    let mut names: Vec<&'static str> = Vec::new();
    for r in results {
        if !names.contains(&r.case) {
            names.push(r.case);
        }
    }
    names
}

/// Column widths of the plain-text table (the status column is last and unpadded).
const TEXT_WIDTHS: [usize; 11] = [34, 9, 10, 8, 8, 9, 11, 11, 6, 9, 0];

/// One result's cells, in the column order of both tables: series, particles, spacing, steps,
/// CG iterations, wall time, E2, Einf, observed order, bound, status.
fn row_cells(results: &[CaseResult], r: &CaseResult) -> [String; 11] {
    [
        r.series.clone(),
        r.particles.to_string(),
        format!("{:.3e}", r.particle_spacing),
        r.substeps.to_string(),
        r.cg_iterations.to_string(),
        format!("{:.3}", r.wall_seconds),
        format_number(r.error.e2),
        format_number(r.error.einf),
        order_text(results, r),
        format_number(r.bound),
        status(r),
    ]
}

/// A plain-text table per case.
pub fn table(results: &[CaseResult]) -> String {
    let mut out = String::new();
    for name in case_names(results) {
        let _ = writeln!(out, "{name}");
        let _ = writeln!(
            out,
            "  {:<34} {:>9} {:>10} {:>8} {:>8} {:>9} {:>11} {:>11} {:>6} {:>9}  status",
            "series", "particles", "spacing m", "steps", "CG it", "wall s", "E2", "Einf", "order", "bound"
        );
        for r in results.iter().filter(|r| r.case == name) {
            let cells = row_cells(results, r);
            let mut line = String::from(" ");
            for (k, cell) in cells.iter().enumerate() {
                let width = TEXT_WIDTHS[k];
                let padded = match k {
                    0 => format!(" {cell:<width$}"),
                    _ if k + 1 == cells.len() => format!("  {cell}"),
                    _ => format!(" {cell:>width$}"),
                };
                line.push_str(&padded);
            }
            let _ = writeln!(out, "{line}");
            for m in &r.metrics {
                let reference = m.reference.map_or_else(String::new, |v| format!(" (reference {})", format_number(v)));
                let _ = writeln!(out, "      {}: {}{}", m.name, format_number(m.value), reference);
            }
        }
    }
    out
}

fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n']) { format!("\"{}\"", text.replace('"', "\"\"")) } else { text.to_owned() }
}

/// The results as CSV, one row per case, series and resolution; metrics as `name=value` pairs.
pub fn csv(results: &[CaseResult]) -> String {
    let mut out = String::from("case,series,level,particles,particle_spacing_m,substeps,cg_iterations,wall_seconds,e2,einf,observed_order,bound,status,metrics\n");
    for r in results {
        let order = observed_order(results, r).map_or_else(String::new, |p| format!("{p:.4}"));
        let metrics: Vec<String> = r.metrics.iter().map(|m| format!("{}={:e}", m.name, m.value)).collect();
        let _ = writeln!(
            out,
            "{},{},{},{},{:e},{},{},{:.6},{:e},{:e},{},{:e},{},{}",
            r.case,
            csv_field(&r.series),
            r.level,
            r.particles,
            r.particle_spacing,
            r.substeps,
            r.cg_iterations,
            r.wall_seconds,
            r.error.e2,
            r.error.einf,
            order,
            r.bound,
            csv_field(&status(r)),
            csv_field(&metrics.join("; "))
        );
    }
    out
}

/// The machine the report ran on: core count and CPU model (Linux `/proc/cpuinfo`).
pub fn machine_description() -> String {
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| info.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|m| m.trim().to_owned()))
        .unwrap_or_else(|| "unknown CPU".to_owned());
    format!("{cores} cores available ({model})")
}

/// The current time in UTC as `YYYY-MM-DD HH:MM UTC` (days to civil date after Hinnant's
/// algorithm, so no date crate is needed).
pub fn utc_now() -> String {
    let seconds = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64;
    let (days, of_day) = (seconds.div_euclid(86_400), seconds.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let day_of_era = z - era * 146_097;
    let year_of_era = (day_of_era - day_of_era / 1460 + day_of_era / 36_524 - day_of_era / 146_096) / 365;
    let day_of_year = day_of_era - (365 * year_of_era + year_of_era / 4 - year_of_era / 100);
    let month_index = (5 * day_of_year + 2) / 153;
    let day = day_of_year - (153 * month_index + 2) / 5 + 1;
    let month = if month_index < 10 { month_index + 3 } else { month_index - 9 };
    let year = year_of_era + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02} {:02}:{:02} UTC", of_day / 3600, of_day % 3600 / 60)
}

/// What the Markdown report says about where and how it was made.
#[derive(Debug, Clone)]
pub struct ReportContext {
    /// The machine (see [`machine_description`]).
    pub machine: String,
    /// When, as text (UTC).
    pub date: String,
    /// The command that regenerates the report.
    pub command: String,
    /// Cases of REFERENCES.md left out, and why.
    pub not_run: Vec<String>,
    /// File name of the plot beside the report, if there is one.
    pub plot: Option<String>,
    /// Markdown appended after the case tables (the measured stability edges).
    pub appendix: String,
}

/// The Markdown report: context, then one table per case with its metrics.
pub fn markdown(results: &[CaseResult], context: &ReportContext, descriptions: &dyn Fn(&str) -> String) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# viscomelt validation report\n");
    let _ = writeln!(out, "- Machine: {}", context.machine);
    let _ = writeln!(out, "- Date: {}", context.date);
    let _ = writeln!(out, "- Regenerate: `{}`", context.command);
    let _ = writeln!(
        out,
        "- Errors: E2 = sqrt(mean((u − u_ref)²)) / max|u_ref| and Einf = max|u − u_ref| / max|u_ref| (REFERENCES.md); \
         the observed order p = log(E2_coarse/E2_fine)/log(dx_coarse/dx_fine) is against the next coarser row. \
         Wall time is the stepping only (setup excluded). `bound` is the E2 bound the tests assert; \
         `reported` rows are not asserted: implicit heat at a fixed long step (a time-step study) and the Weiler viscosity operator (a comparison with the default strain operator).\n"
    );
    let total: f64 = results.iter().map(|r| r.wall_seconds).sum();
    let passing = results.iter().filter(|r| r.passes()).count();
    let _ = writeln!(out, "{passing} of {} rows inside their bounds; {:.1} s of stepping in all.\n", results.len(), total);
    if !context.not_run.is_empty() {
        let _ = writeln!(out, "Not run:\n");
        for line in &context.not_run {
            let _ = writeln!(out, "- {line}");
        }
        let _ = writeln!(out);
    }
    if let Some(plot) = &context.plot {
        let _ = writeln!(out, "![error against wall time]({plot})\n");
    }
    for name in case_names(results) {
        let _ = writeln!(out, "## {name}\n\n{}\n", descriptions(name));
        let _ = writeln!(out, "| series | particles | spacing (m) | steps | CG it. | wall (s) | E2 | Einf | order | bound | status |");
        let _ = writeln!(out, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|");
        for r in results.iter().filter(|r| r.case == name) {
            let _ = writeln!(out, "| {} |", row_cells(results, r).join(" | "));
        }
        let _ = writeln!(out);
        for r in results.iter().filter(|r| r.case == name && !r.metrics.is_empty()) {
            let items: Vec<String> = r
                .metrics
                .iter()
                .map(|m| match m.reference {
                    Some(v) => format!("{} {} (ref. {})", m.name, format_number(m.value), format_number(v)),
                    None => format!("{} {}", m.name, format_number(m.value)),
                })
                .collect();
            let _ = writeln!(out, "- {} at {:.3e} m: {}", r.series, r.particle_spacing, items.join("; "));
        }
        let _ = writeln!(out);
    }
    out.push_str(&context.appendix);
    out
}

/// Which suite a report is of: it names the files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Suite {
    /// The reference cases: `validation.md`, `validation.csv`, `validation.png`.
    Reference,
    /// The stress cases: `stress.md`, `stress.csv` (no plot: their errors are ratios to bounds).
    Stress,
}

impl Suite {
    fn stem(self) -> &'static str {
        match self {
            Suite::Reference => "validation",
            Suite::Stress => "stress",
        }
    }

    /// The files a report of this suite writes into its directory.
    pub fn files(self, dir: &Path) -> Vec<PathBuf> {
        let mut files = vec![dir.join(format!("{}.md", self.stem())), dir.join(format!("{}.csv", self.stem()))];
        if self == Suite::Reference {
            files.push(dir.join(format!("{}.png", self.stem())));
        }
        files
    }
}

/// Writes the Markdown report, the CSV and (reference suite) the plot into `dir`, each
/// atomically; returns their paths. `command` is what regenerates them.
pub fn write_report(results: &[CaseResult], suite: Suite, dir: &Path, command: &str, appendix: &str) -> Result<Vec<PathBuf>, ValidateError> {
    let files = suite.files(dir);
    let context = ReportContext {
        machine: machine_description(),
        date: utc_now(),
        command: command.to_owned(),
        not_run: if suite == Suite::Reference { super::NOT_RUN.iter().map(|s| (*s).to_owned()).collect() } else { Vec::new() },
        plot: files.get(2).and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned()),
        appendix: appendix.to_owned(),
    };
    write_atomically(&files[0], markdown(results, &context, &super::describe).as_bytes())?;
    write_atomically(&files[1], csv(results).as_bytes())?;
    if let Some(png) = files.get(2) {
        plot(results, png, &super::is_exactness_check)?;
    }
    Ok(files)
}

/// Writes `bytes` to `path` through a synced temporary file and a rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), ValidateError> {
    let error = |e: std::io::Error| ValidateError::Write { path: path.to_path_buf(), message: e.to_string() };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(error)?;
    }
    let temporary = temporary_name(path);
    let mut file = std::fs::File::create(&temporary).map_err(error)?;
    file.write_all(bytes).map_err(error)?;
    file.sync_all().map_err(error)?;
    drop(file);
    std::fs::rename(&temporary, path).map_err(error)
}

fn temporary_name(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Plots E2 against wall time, log-log, one series per case and variant (points joined from
/// coarse to fine), into a PNG at `path` (written through a temporary file). Two panels: the
/// comparisons with exact solutions, and the checks whose error is round-off (`exactness`
/// names those cases), so that neither squeezes the other's axis.
pub fn plot(results: &[CaseResult], path: &Path, exactness: &dyn Fn(&str) -> bool) -> Result<(), ValidateError> {
    let plot_error = |message: String| ValidateError::Write { path: path.to_path_buf(), message };
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).map_err(|_| plot_error("the bundled font does not load".to_owned()))?;
    let points: Vec<&CaseResult> = results.iter().filter(|r| r.error.e2 > 0.0 && r.error.e2.is_finite() && r.wall_seconds > 0.0).collect();
    let (width, height) = (2400u32, 1100u32);
    // The bitmap backend picks its encoder from the extension, so the temporary name keeps `.png`.
    let temporary = path.with_extension("partial.png");
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| plot_error(e.to_string()))?;
    }
    {
        let root = BitMapBackend::new(&temporary, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_error(e.to_string()))?;
        let panels = root.split_evenly((1, 2));
        let cases = case_names(results);
        let reference: Vec<&CaseResult> = points.iter().copied().filter(|r| !exactness(r.case)).collect();
        let round_off: Vec<&CaseResult> = points.iter().copied().filter(|r| exactness(r.case)).collect();
        draw_panel(&panels[0], "E2 against wall time: exact solutions", &reference, &cases).map_err(plot_error)?;
        draw_panel(&panels[1], "E2 against wall time: conservation and exactness (round-off)", &round_off, &cases).map_err(plot_error)?;
        root.present().map_err(|e| plot_error(e.to_string()))?;
    }
    // Synced, then renamed into place: the PNG is whole or absent.
    std::fs::File::open(&temporary).and_then(|f| f.sync_all()).map_err(|e| plot_error(e.to_string()))?;
    std::fs::rename(&temporary, path).map_err(|e| plot_error(e.to_string()))
}

/// One log-log panel with its legend in a column to the right of the chart (so it never covers
/// data); the marker shape follows the case (`cases` gives the order), the colour the series.
fn draw_panel<DB: DrawingBackend>(panel: &DrawingArea<DB, plotters::coord::Shift>, title: &str, points: &[&CaseResult], cases: &[&'static str]) -> Result<(), String> {
    let text = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let chart_width = panel.dim_in_pixel().0 * 62 / 100;
    let (area, legend) = panel.split_horizontally(chart_width);
    let bounds = |values: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        if lo.is_finite() { (lo / 2.0, hi * 3.0) } else { (1e-3, 1.0) }
    };
    let (t_lo, t_hi) = bounds(&mut points.iter().map(|r| r.wall_seconds));
    let (e_lo, e_hi) = bounds(&mut points.iter().map(|r| r.error.e2));
    let mut chart = ChartBuilder::on(&area)
        .caption(title, ("sans-serif", 24))
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d((t_lo..t_hi).log_scale(), (e_lo..e_hi).log_scale())
        .map_err(text)?;
    chart
        .configure_mesh()
        .x_desc("wall time of the stepping (s)")
        .y_desc("E2")
        .label_style(("sans-serif", 16))
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(text)?;
    let mut series: Vec<(&'static str, &str)> = Vec::new();
    for r in points {
        if !series.contains(&(r.case, r.series.as_str())) {
            series.push((r.case, r.series.as_str()));
        }
    }
    for (index, (case, label)) in series.iter().enumerate() {
        let colour = Palette99::pick(index).to_rgba();
        let mut line: Vec<(f64, f64)> = points.iter().filter(|r| r.case == *case && r.series == *label).map(|r| (r.wall_seconds, r.error.e2)).collect();
        line.sort_by(|a, b| a.0.total_cmp(&b.0));
        let marker = cases.iter().position(|c| c == case).unwrap_or(0) % 3;
        chart.draw_series(LineSeries::new(line.clone(), colour.stroke_width(2))).map_err(text)?;
        match marker {
            0 => chart.draw_series(line.iter().map(|&p| Circle::new(p, 5, colour.filled()))).map(|_| ()),
            1 => chart.draw_series(line.iter().map(|&p| TriangleMarker::new(p, 6, colour.filled()))).map(|_| ()),
            _ => chart.draw_series(line.iter().map(|&p| Cross::new(p, 5, colour.stroke_width(2)))).map(|_| ()),
        }
        .map_err(text)?;
        // The legend entry: line, marker, label, one row each from the top of the column.
        let y = 60 + 18 * index as i32;
        legend.draw(&PathElement::new(vec![(10, y), (40, y)], colour.stroke_width(2))).map_err(text)?;
        match marker {
            0 => legend.draw(&Circle::new((25, y), 5, colour.filled())),
            1 => legend.draw(&TriangleMarker::new((25, y), 6, colour.filled())),
            _ => legend.draw(&Cross::new((25, y), 5, colour.stroke_width(2))),
        }
        .map_err(text)?;
        legend.draw(&Text::new(format!("{case} {label}"), (50, y - 7), ("sans-serif", 13))).map_err(text)?;
    }
    Ok(())
}
