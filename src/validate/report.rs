//! The validation report: a text table per case, a CSV, a Markdown report and a PNG plot of
//! accuracy against cost (E2 / bound against wall time, log-log, one panel per case family:
//! [`plot`]). Files are written to a temporary name, synced and renamed, so a report is whole
//! or absent.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::element::{ComposedElement, DashedPathElement};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{CaseResult, Family, ValidateError, observed_order};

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
         `reported` rows are not asserted: implicit heat at a fixed long step (a time-step study), the Weiler viscosity operator (a comparison with the default strain operator) \
         and the Nusselt film (a known defect of the colliders' drag, its bound note).\n"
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
        let _ = writeln!(out, "![E2 / bound against wall time, one panel per case family]({plot})\n");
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
        plot(results, png, &super::family_of, &super::nominal_bound)?;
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


/// The prefix of the parameter a case sweeps within one solver variant (the jump number J):
/// a series label reads `variant[ J=…][, quantity]`.
const SWEEP_PREFIX: &str = "J=";

/// Tableau 10, a qualitative palette of clearly distinct colours on white: one per case (and
/// swept parameter) of a panel.
const CASE_COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The colour of what is not a case: the bound line, the keys' samples, the variant markers in a
/// legend.
const INK: RGBColor = RGBColor(50, 50, 50);
/// The colour of a legend's headings and notes.
const NOTE: RGBColor = RGBColor(110, 110, 110);

/// Panels per row; the rows follow from the number of families.
const GRID_COLUMNS: usize = 3;
/// One panel's cell, px: its chart and, beside it, its legend column.
const CELL_SIZE: (u32, u32) = (800, 700);
/// The strip above the panels: the title and the key the panels share.
const HEADER_HEIGHT: u32 = 100;
/// The strip of a cell above its chart and legend: the family's title.
const PANEL_TITLE_HEIGHT: u32 = 40;
/// The chart's share of a cell's width, per cent; the legend column has the rest.
const CHART_SHARE_PERCENT: u32 = 71;
/// Marker radius, px.
const MARKER_RADIUS: f64 = 6.0;
/// A legend entry's font size, px.
const LEGEND_FONT: u32 = 15;
/// The pitch of a legend's rows, px.
const LEGEND_ROW: i32 = 21;

/// A series label taken apart.
#[derive(Debug, Clone, PartialEq)]
struct SeriesLabel {
    /// The solver variant (the marker shape), e.g. `dfsph visc-implicit weiler`.
    variant: String,
    /// The swept parameter, e.g. `J=1e3`.
    parameter: Option<String>,
    /// What the series measures where a case reports two things, e.g. `rest`.
    quantity: Option<String>,
}

impl SeriesLabel {
    fn parse(series: &str) -> Self {
        let (main, quantity) = match series.split_once(", ") {
            Some((main, quantity)) => (main, Some(quantity.to_owned())),
            None => (series, None),
        };
        let parameter = main.split_whitespace().find(|t| t.starts_with(SWEEP_PREFIX)).map(str::to_owned);
        let variant: Vec<&str> = main.split_whitespace().filter(|t| !t.starts_with(SWEEP_PREFIX)).collect();
        let variant = if variant.is_empty() { "default solvers".to_owned() } else { variant.join(" ") };
        Self { variant, parameter, quantity }
    }
}

/// One series of a panel: a case's results under one label.
#[derive(Debug, Clone, PartialEq)]
struct PanelSeries {
    /// Index into the panel's `cases`: the colour.
    case: usize,
    /// Index into the panel's `variants`: the marker shape.
    variant: usize,
    /// No bound of its own (a comparison): drawn dashed and hollow.
    reported: bool,
    /// (wall time s, E2 / bound), coarse to fine; 0 where E2 is exactly 0.
    points: Vec<(f64, f64)>,
}

/// A legend entry for a solver variant.
#[derive(Debug, Clone, PartialEq)]
struct VariantEntry {
    label: String,
    /// Every series of the variant in the panel is reported, not asserted.
    reported: bool,
}

/// What one family's panel draws.
#[derive(Debug, Clone, PartialEq)]
struct Panel {
    family: Family,
    /// The colour legend: each case, with its swept parameter or second quantity where it has
    /// several series of one variant.
    cases: Vec<String>,
    /// The shape legend.
    variants: Vec<VariantEntry>,
    series: Vec<PanelSeries>,
}

/// E2 over the bound the plot divides by: the result's own, or, for a reported series (no
/// bound of its own), the case's nominal bound. `None` where either is not a finite number.
fn normalised_error(result: &CaseResult, nominal_bound: Option<f64>) -> Option<f64> {
    let bound = if result.bound.is_finite() { Some(result.bound) } else { nominal_bound };
    bound.filter(|b| b.is_finite() && *b > 0.0).map(|b| result.error.e2 / b).filter(|e| e.is_finite() && *e >= 0.0)
}

/// One panel per family, in [`Family::ALL`]'s order (a family without results gets an empty one).
fn build_panels(results: &[CaseResult], family_of: &dyn Fn(&str) -> Option<Family>, nominal_bound: &dyn Fn(&str) -> Option<f64>) -> Vec<Panel> {
    Family::ALL
        .iter()
        .map(|&family| {
            let members: Vec<&CaseResult> = results.iter().filter(|r| family_of(r.case) == Some(family)).collect();
            build_panel(family, &members, nominal_bound)
        })
        .collect()
}

/// Whether `case` sweeps a parameter (for `quantity`): some variant of it runs at several
/// values, as V4 at J = 10, 100, 1000, not each variant at its own.
fn sweeps_parameter(labels: &[(&'static str, &str, SeriesLabel)], case: &str, quantity: Option<&str>) -> bool {
    let of_case = || labels.iter().filter(|(c, _, l)| *c == case && l.quantity.as_deref() == quantity).map(|(_, _, l)| l);
    of_case().any(|variant| {
        let mut values: Vec<Option<&str>> = of_case().filter(|l| l.variant == variant.variant).map(|l| l.parameter.as_deref()).collect();
        values.sort_unstable();
        values.dedup();
        values.len() > 1
    })
}

fn build_panel(family: Family, members: &[&CaseResult], nominal_bound: &dyn Fn(&str) -> Option<f64>) -> Panel {
    let mut labels: Vec<(&'static str, &str, SeriesLabel)> = Vec::new();
    for r in members {
        if !labels.iter().any(|(case, series, _)| *case == r.case && *series == r.series) {
            labels.push((r.case, r.series.as_str(), SeriesLabel::parse(&r.series)));
        }
    }
    let mut panel = Panel { family, cases: Vec::new(), variants: Vec::new(), series: Vec::new() };
    for (case, series, label) in &labels {
        let mut rows: Vec<&CaseResult> = members.iter().copied().filter(|r| r.case == *case && r.series == *series).collect();
        rows.sort_by_key(|r| r.level);
        let points: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.wall_seconds.is_finite() && r.wall_seconds > 0.0)
            .filter_map(|r| normalised_error(r, nominal_bound(r.case)).map(|e| (r.wall_seconds, e)))
            .collect();
        if points.is_empty() {
            continue;
        }
        let swept = sweeps_parameter(&labels, case, label.quantity.as_deref());
        let mut name = (*case).to_owned();
        if let Some(parameter) = label.parameter.as_deref().filter(|_| swept) {
            name = format!("{name} {parameter}");
        }
        if let Some(quantity) = &label.quantity {
            name = format!("{name}, {quantity}");
        }
        let case_index = panel.cases.iter().position(|c| *c == name).unwrap_or_else(|| {
            panel.cases.push(name);
            panel.cases.len() - 1
        });
        let reported = rows.iter().any(|r| !r.bound.is_finite());
        let variant_index = match panel.variants.iter().position(|v| v.label == label.variant) {
            Some(index) => {
                panel.variants[index].reported &= reported;
                index
            }
            None => {
                panel.variants.push(VariantEntry { label: label.variant.clone(), reported });
                panel.variants.len() - 1
            }
        };
        panel.series.push(PanelSeries { case: case_index, variant: variant_index, reported, points });
    }
    panel
}

/// The axes every panel shares, both log: wall time (s) and E2 / bound, and the height at which
/// an E2 of exactly 0 is drawn (a row at the bottom, under every other value).
#[derive(Debug, Clone, Copy)]
struct SharedAxes {
    time: (f64, f64),
    error: (f64, f64),
    zero_row: f64,
}

impl SharedAxes {
    fn of(panels: &[Panel]) -> Self {
        let points = || panels.iter().flat_map(|p| &p.series).flat_map(|s| &s.points);
        let extent = |values: &mut dyn Iterator<Item = f64>| values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let (t_lo, t_hi) = extent(&mut points().map(|p| p.0));
        let (e_lo, e_hi) = extent(&mut points().map(|p| p.1).filter(|e| *e > 0.0));
        let time = if t_lo.is_finite() { (t_lo / 2.0, t_hi * 4.0) } else { (1e-3, 1e3) };
        // Whole decades: one spare below the smallest error (the zero row), and the bound line
        // always in view.
        let (bottom, top) = if e_lo.is_finite() { (e_lo.log10().floor() - 1.0, (2.0 * e_hi).log10().ceil().max(1.0)) } else { (-6.0, 1.0) };
        Self { time, error: (10f64.powf(bottom), 10f64.powf(top)), zero_row: 10f64.powf(bottom + 0.3) }
    }

    /// Where a point's error is drawn.
    fn height(&self, error: f64) -> f64 {
        if error > 0.0 { error } else { self.zero_row }
    }
}

/// Marker shapes, one per solver variant of a panel in order of appearance (they repeat only
/// past eight variants).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Marker {
    Circle,
    Square,
    TriangleUp,
    Diamond,
    TriangleDown,
    Star,
    TriangleRight,
    TriangleLeft,
}

impl Marker {
    const ALL: [Marker; 8] = [
        Marker::Circle,
        Marker::Square,
        Marker::TriangleUp,
        Marker::Diamond,
        Marker::TriangleDown,
        Marker::Star,
        Marker::TriangleRight,
        Marker::TriangleLeft,
    ];

    fn nth(index: usize) -> Self {
        Self::ALL[index % Self::ALL.len()]
    }

    /// The outline, px about the centre (y down), scaled so the shapes look about equally big.
    fn vertices(self, radius: f64) -> Vec<(i32, i32)> {
        let regular = |corners: usize, start_degrees: f64, scale: f64| -> Vec<(f64, f64)> {
            (0..corners)
                .map(|k| {
                    let angle = (start_degrees + 360.0 * k as f64 / corners as f64).to_radians();
                    (scale * radius * angle.cos(), scale * radius * angle.sin())
                })
                .collect()
        };
        let outline = match self {
            Marker::Circle => regular(20, 0.0, 1.0),
            Marker::Square => regular(4, 45.0, 1.2),
            Marker::TriangleUp => regular(3, -90.0, 1.4),
            Marker::Diamond => regular(4, 0.0, 1.35),
            Marker::TriangleDown => regular(3, 90.0, 1.4),
            Marker::Star => {
                let (outer, inner) = (regular(5, -90.0, 1.5), regular(5, -54.0, 0.65));
                outer.into_iter().zip(inner).flat_map(|(o, i)| [o, i]).collect()
            }
            Marker::TriangleRight => regular(3, 0.0, 1.4),
            Marker::TriangleLeft => regular(3, 180.0, 1.4),
        };
        outline.into_iter().map(|(x, y)| (x.round() as i32, y.round() as i32)).collect()
    }
}

/// A marker drawn at a point: its filled outline (px about the point) and its stroke.
type MarkerElement<C, DB> = ComposedElement<C, DB, Polygon<(i32, i32)>, PathElement<(i32, i32)>>;

/// A marker at `at`: filled in `colour`, or hollow (white inside) for a reported series.
fn marker_element<C, DB: DrawingBackend>(
    at: C,
    marker: Marker,
    colour: RGBAColor,
    hollow: bool,
) -> MarkerElement<C, DB> {
    let outline = marker.vertices(MARKER_RADIUS);
    let mut closed = outline.clone();
    closed.push(outline[0]);
    let fill = if hollow { WHITE.to_rgba() } else { colour };
    EmptyElement::at(at) + Polygon::new(outline, fill.filled()) + PathElement::new(closed, colour.stroke_width(2))
}

/// A line sample for a key or legend: solid, or dashed for reported series.
fn line_sample<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    from: (i32, i32),
    length: i32,
    style: ShapeStyle,
    dashed: bool,
) -> Result<(), String> {
    let ends = vec![from, (from.0 + length, from.1)];
    let drawn = if dashed { area.draw(&DashedPathElement::new(ends, 7, 4, style)) } else { area.draw(&PathElement::new(ends, style)) };
    drawn.map_err(|e| e.to_string())
}

/// The distinct colours of a panel's `count` cases: the palette, or evenly spaced hues past it.
fn case_colours(count: usize) -> Vec<RGBAColor> {
    if count <= CASE_COLOURS.len() {
        CASE_COLOURS[..count].iter().map(|c| c.to_rgba()).collect()
    } else {
        (0..count).map(|k| HSLColor(k as f64 / count as f64, 0.7, 0.42).to_rgba()).collect()
    }
}

fn left_centred(size: u32, colour: RGBColor) -> TextStyle<'static> {
    ("sans-serif", size).into_font().color(&colour).pos(Pos::new(HPos::Left, VPos::Center))
}

/// Plots the accuracy–cost picture of the reference suite into a PNG at `path` (written through
/// a temporary file): small multiples, one panel per case family (`family_of` names a case's;
/// cases with none are left out), all on the same log-log axes: the wall time of the stepping
/// against E2 divided by the case's bound, so a point under the line at 1 passes. Reported
/// series (no bound of their own: time-step studies and the Weiler operator) are divided by
/// the case's nominal bound (`nominal_bound`) and drawn dashed and hollow. In a panel the
/// colour is the case (and its swept J, or its second quantity, where it has several) and the
/// marker shape the solver variant; points are joined coarse to fine; an E2 of exactly 0 sits
/// on the bottom row.
pub fn plot(
    results: &[CaseResult],
    path: &Path,
    family_of: &dyn Fn(&str) -> Option<Family>,
    nominal_bound: &dyn Fn(&str) -> Option<f64>,
) -> Result<(), ValidateError> {
    let plot_error = |message: String| ValidateError::Write { path: path.to_path_buf(), message };
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).map_err(|_| plot_error("the bundled font does not load".to_owned()))?;
    let panels = build_panels(results, family_of, nominal_bound);
    let axes = SharedAxes::of(&panels);
    let rows = panels.len().div_ceil(GRID_COLUMNS);
    let size = (CELL_SIZE.0 * GRID_COLUMNS as u32, HEADER_HEIGHT + CELL_SIZE.1 * rows as u32);
    // The bitmap backend picks its encoder from the extension, so the temporary name keeps `.png`.
    let temporary = path.with_extension("partial.png");
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| plot_error(e.to_string()))?;
    }
    {
        let root = BitMapBackend::new(&temporary, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_error(e.to_string()))?;
        let (header, grid) = root.split_vertically(HEADER_HEIGHT);
        draw_header(&header).map_err(plot_error)?;
        for (index, (cell, panel)) in grid.split_evenly((rows, GRID_COLUMNS)).iter().zip(&panels).enumerate() {
            // Axis titles once per column (under the lowest panel) and once per row (the first).
            let lowest_in_column = index + GRID_COLUMNS >= panels.len();
            draw_panel(cell, panel, &axes, lowest_in_column, index % GRID_COLUMNS == 0).map_err(plot_error)?;
        }
        root.present().map_err(|e| plot_error(e.to_string()))?;
    }
    // Synced, then renamed into place: the PNG is whole or absent.
    std::fs::File::open(&temporary).and_then(|f| f.sync_all()).map_err(|e| plot_error(e.to_string()))?;
    std::fs::rename(&temporary, path).map_err(|e| plot_error(e.to_string()))
}

/// The title and the key every panel shares: line and marker styles, the bound line.
fn draw_header<DB: DrawingBackend>(header: &DrawingArea<DB, Shift>) -> Result<(), String> {
    let text = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let title = "Validation: E2 / bound against the wall time of the stepping, one panel per case family (same axes in every panel)";
    header.draw(&Text::new(title, (24, 30), left_centred(28, RGBColor(0, 0, 0)))).map_err(text)?;
    let key_style = left_centred(17, INK);
    let y = 74;
    let mut x = 24;
    let label = |x: &mut i32, words: &str| -> Result<(), String> {
        header.draw(&Text::new(words.to_owned(), (*x, y), key_style.clone())).map_err(text)?;
        let (width, _) = header.estimate_text_size(words, &key_style).map_err(text)?;
        *x += width as i32 + 40;
        Ok(())
    };
    line_sample(header, (x, y), 40, INK.stroke_width(2), false)?;
    header.draw(&marker_element((x + 20, y), Marker::Circle, INK.to_rgba(), false)).map_err(text)?;
    x += 52;
    label(&mut x, "asserted: E2 / the series' bound (≤ 1 passes)")?;
    line_sample(header, (x, y), 40, INK.stroke_width(2), true)?;
    header.draw(&marker_element((x + 20, y), Marker::Circle, INK.to_rgba(), true)).map_err(text)?;
    x += 52;
    label(&mut x, "reported, not asserted: E2 / the case's nominal bound")?;
    line_sample(header, (x, y), 40, BLACK.stroke_width(2), true)?;
    x += 52;
    label(&mut x, "bound")?;
    label(&mut x, "colour: case · shape: solver variant · points joined coarse → fine")
}

/// One family's panel: the chart on the shared axes, its legend in a column to the right (so
/// it never covers data). `x_title` and `y_title` say whether the panel carries the axis titles.
fn draw_panel<DB: DrawingBackend>(
    cell: &DrawingArea<DB, Shift>,
    panel: &Panel,
    axes: &SharedAxes,
    x_title: bool,
    y_title: bool,
) -> Result<(), String> {
    let text = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let (title, body) = cell.split_vertically(PANEL_TITLE_HEIGHT);
    title.draw(&Text::new(panel.family.title(), (20, PANEL_TITLE_HEIGHT as i32 / 2 + 4), left_centred(22, RGBColor(0, 0, 0)))).map_err(text)?;
    let (area, legend) = body.split_horizontally(body.dim_in_pixel().0 * CHART_SHARE_PERCENT / 100);
    let mut chart = ChartBuilder::on(&area)
        .margin(14)
        .x_label_area_size(if x_title { 58 } else { 34 })
        .y_label_area_size(if y_title { 78 } else { 56 })
        .build_cartesian_2d((axes.time.0..axes.time.1).log_scale(), (axes.error.0..axes.error.1).log_scale())
        .map_err(text)?;
    chart
        .configure_mesh()
        .x_desc(if x_title { "wall time of the stepping (s)" } else { "" })
        .y_desc(if y_title { "E2 / bound" } else { "" })
        .axis_desc_style(("sans-serif", 18))
        .label_style(("sans-serif", 15))
        .bold_line_style(RGBColor(200, 200, 200))
        .light_line_style(RGBColor(240, 240, 240))
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(text)?;
    // The zero row's tick label, left of the axis beside the other tick labels.
    let (zero_x, zero_y) = chart.backend_coord(&(axes.time.0, axes.zero_row));
    let origin = area.get_base_pixel();
    let zero_label = ("sans-serif", 15).into_font().color(&BLACK).pos(Pos::new(HPos::Right, VPos::Center));
    area.draw(&Text::new("E2 = 0", (zero_x - origin.0 - 8, zero_y - origin.1), zero_label)).map_err(text)?;
    let bound_label = ("sans-serif", 15).into_font().color(&INK).pos(Pos::new(HPos::Right, VPos::Bottom));
    chart.draw_series(DashedLineSeries::new([(axes.time.0, 1.0), (axes.time.1, 1.0)], 10, 6, BLACK.stroke_width(2))).map_err(text)?;
    chart.draw_series(std::iter::once(EmptyElement::at((axes.time.1, 1.0)) + Text::new("bound", (-6, -3), bound_label))).map_err(text)?;
    let colours = case_colours(panel.cases.len());
    // Reported series first, so the asserted ones are drawn over them.
    let mut order: Vec<&PanelSeries> = panel.series.iter().collect();
    order.sort_by_key(|s| !s.reported);
    for series in order {
        let colour = colours[series.case];
        let marker = Marker::nth(series.variant);
        let line: Vec<(f64, f64)> = series.points.iter().map(|&(t, e)| (t, axes.height(e))).collect();
        if series.reported {
            chart.draw_series(DashedLineSeries::new(line.clone(), 8, 5, colour.stroke_width(2))).map_err(text)?;
        } else {
            chart.draw_series(LineSeries::new(line.clone(), colour.stroke_width(2))).map_err(text)?;
        }
        chart.draw_series(line.into_iter().map(|p| marker_element(p, marker, colour, series.reported))).map_err(text)?;
    }
    draw_legend(&legend, panel, &colours)
}

/// A panel's legend: a colour per case, then a shape per solver variant (dashed and hollow, with
/// a note, where every series of the variant is reported, not asserted).
fn draw_legend<DB: DrawingBackend>(legend: &DrawingArea<DB, Shift>, panel: &Panel, colours: &[RGBAColor]) -> Result<(), String> {
    let text = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let entry = left_centred(LEGEND_FONT, INK);
    let note = left_centred(LEGEND_FONT - 2, NOTE);
    let mut y = 24;
    if panel.series.is_empty() {
        return legend.draw(&Text::new("no results in this report", (8, y), note)).map(|_| ()).map_err(text);
    }
    legend.draw(&Text::new("colour: case", (8, y), note.clone())).map_err(text)?;
    for (name, colour) in panel.cases.iter().zip(colours) {
        y += LEGEND_ROW;
        line_sample(legend, (8, y), 30, colour.stroke_width(5), false)?;
        legend.draw(&Text::new(name.clone(), (46, y), entry.clone())).map_err(text)?;
    }
    y += LEGEND_ROW + LEGEND_ROW / 2;
    legend.draw(&Text::new("shape: solver variant", (8, y), note.clone())).map_err(text)?;
    for (index, variant) in panel.variants.iter().enumerate() {
        y += LEGEND_ROW;
        line_sample(legend, (8, y), 30, INK.stroke_width(2), variant.reported)?;
        legend.draw(&marker_element((23, y), Marker::nth(index), INK.to_rgba(), variant.reported)).map_err(text)?;
        legend.draw(&Text::new(variant.label.clone(), (46, y), entry.clone())).map_err(text)?;
        if variant.reported {
            y += LEGEND_ROW - 4;
            legend.draw(&Text::new("reported, not asserted", (46, y), note.clone())).map_err(text)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::validate::{Case, ErrorNorms, family_of, nominal_bound};

    fn result(case: &'static str, series: &str, level: usize, e2: f64, bound: f64) -> CaseResult {
        CaseResult {
            case,
            series: series.to_owned(),
            level,
            particles: 1000,
            particle_spacing: 1e-3,
            substeps: 10,
            cg_iterations: 0,
            wall_seconds: 1.0 + level as f64,
            error: ErrorNorms::scalar(e2),
            bound,
            metrics: Vec::new(),
            failure: None,
        }
    }

    #[test]
    fn every_case_is_drawn_in_its_familys_panel_as_e2_over_its_bound() {
        let results: Vec<CaseResult> =
            Case::ALL.iter().map(|c| result(c.name(), "dfsph visc-implicit", 0, 0.3 * c.bound().0, c.bound().0)).collect();
        let panels = build_panels(&results, &family_of, &nominal_bound);
        assert_eq!(panels.iter().map(|p| p.family).collect::<Vec<_>>(), Family::ALL.to_vec());
        for case in Case::ALL {
            let panel = panels.iter().find(|p| p.family == case.family()).expect("a panel per family");
            let colour = panel.cases.iter().position(|c| c == case.name()).unwrap_or_else(|| panic!("{} not in its panel", case.name()));
            let series = panel.series.iter().find(|s| s.case == colour).expect("the case's series");
            assert_eq!(series.points, vec![(1.0, 0.3 * case.bound().0 / case.bound().0)]);
            assert!(!series.reported);
        }
        assert!(panels.iter().all(|p| p.variants.len() == 1));
    }

    #[test]
    fn reported_series_use_the_nominal_bound_and_a_sweep_gets_a_colour_per_parameter() {
        let (bingham, nominal) = (Case::V4Bingham.name(), Case::V4Bingham.bound().0);
        let results = vec![
            result(bingham, "dfsph visc-implicit J=1e1", 1, 0.05, nominal),
            result(bingham, "dfsph visc-implicit J=1e1", 0, 0.1, nominal),
            result(bingham, "dfsph visc-implicit J=1e2", 0, 0.2, nominal),
            result(bingham, "dfsph visc-implicit weiler J=1e1", 0, 0.7, f64::INFINITY),
            result(Case::V2GnfCouette.name(), "dfsph visc-implicit J=1e3", 0, 0.0, 0.1),
        ];
        let panels = build_panels(&results, &family_of, &nominal_bound);
        let panel = panels.iter().find(|p| p.family == Family::NonNewtonianFlow).expect("the V4 panel");
        // The GNF case has one J per variant: its colour is the case alone.
        assert_eq!(panel.cases, ["v4-bingham J=1e1", "v4-bingham J=1e2", "v2-gnf-couette"]);
        let labels: Vec<(&str, bool)> = panel.variants.iter().map(|v| (v.label.as_str(), v.reported)).collect();
        assert_eq!(labels, [("dfsph visc-implicit", false), ("dfsph visc-implicit weiler", true)]);
        let series = |case, variant, reported, points: &[(f64, f64)]| PanelSeries { case, variant, reported, points: points.to_vec() };
        assert_eq!(
            panel.series,
            [
                series(0, 0, false, &[(1.0, 0.1 / nominal), (2.0, 0.05 / nominal)]),
                series(1, 0, false, &[(1.0, 0.2 / nominal)]),
                series(0, 1, true, &[(1.0, 0.7 / nominal)]),
                series(2, 0, false, &[(1.0, 0.0)]),
            ]
        );
        let axes = SharedAxes::of(&panels);
        assert!(axes.height(0.0) < 0.05 / nominal && axes.height(0.0) > axes.error.0, "E2 = 0 drawn on the bottom row");
    }

    #[test]
    fn a_second_quantity_is_its_own_colour_beside_the_same_variant() {
        let slump = Case::HeapSlump.name();
        let results = vec![result(slump, "dfsph visc-implicit", 0, 0.01, 0.05), result(slump, "dfsph visc-implicit, rest", 0, 0.01, 0.1)];
        let panels = build_panels(&results, &family_of, &nominal_bound);
        let panel = panels.iter().find(|p| p.family == Family::RestAndContact).expect("the heap panel");
        assert_eq!(panel.cases, ["heap-slump", "heap-slump, rest"]);
        assert_eq!(panel.variants.len(), 1);
        assert_eq!(panel.series[1].points, vec![(1.0, 0.01 / 0.1)]);
    }
}
