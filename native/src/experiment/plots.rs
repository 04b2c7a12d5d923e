//! SVG plots of experiment results.
//!
//! No font feature of `plotters` is enabled: the SVG backend only writes `<text>` elements and leaves the
//! font to the viewer, and plotters' built-in size estimate is good enough for layout, so no font file
//! is needed at build or run time.

use std::ffi::OsString;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use plotters::chart::MeshStyle;
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// One named line: (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// A shaded x-range with a label, e.g. "task 2: bottle-from-sink" from step 2000 to 4000.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    pub label: String,
    pub start: f64,
    pub end: f64,
}

/// A step range during which `module` was the active one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActivitySpan {
    pub module: usize,
    pub start: f64,
    pub end: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot write plot {}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("cannot draw plot: {0}")]
    Draw(String),
    /// Refused rather than drawn as a blank chart, so that a broken metric pipeline gets noticed.
    #[error("nothing to plot: no finite data points")]
    Empty,
}

/// Plotters' error is generic over the backend; only its message is of use to a caller.
impl From<DrawingAreaErrorKind<io::Error>> for PlotError {
    fn from(e: DrawingAreaErrorKind<io::Error>) -> Self {
        PlotError::Draw(e.to_string())
    }
}

const WIDE: (u32, u32) = (900, 500);
const FONT: &str = "sans-serif";

/// Okabe-Ito plus two: colour-blind safe, so methods stay distinguishable on screen and in print.
const PALETTE: [u32; 8] = [
    0x0072B2, 0xD55E00, 0x009E73, 0xCC79A7, 0xE69F00, 0x56B4E9, 0x6E6E6E, 0x962828,
];

/// Two alternating greys, so that adjacent task regions can be told apart.
const REGION_SHADES: [RGBColor; 2] = [RGBColor(238, 238, 238), RGBColor(224, 224, 224)];

fn colour(i: usize) -> RGBColor {
    let c = PALETTE[i % PALETTE.len()];
    RGBColor((c >> 16) as u8, (c >> 8) as u8, c as u8)
}

/// Line chart of several series over optional shaded task regions, with a linear or log y axis. The x
/// axis spans the regions too, so a task the data has not reached yet still shows.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    regions: &[Region],
    log_y: bool,
) -> Result<(), PlotError> {
    // A log axis cannot show non-positive values, so they are dropped like NaN rather than failing.
    let keep = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && (!log_y || y > 0.0);
    let lines: Vec<(&str, Vec<_>)> = series
        .iter()
        .map(|s| (s.name.as_str(), s.points.iter().copied().filter(keep).collect()))
        .collect();
    let xs = bounds(lines.iter().flat_map(|l| &l.1).map(|p| p.0)).ok_or(PlotError::Empty)?;
    let ys = bounds(lines.iter().flat_map(|l| &l.1).map(|p| p.1)).ok_or(PlotError::Empty)?;
    let xs = pad(region_bounds(regions).map_or(xs, |r| union(xs, r)), 0.0);
    let labels = (title, x_label, y_label);
    render(path, WIDE, |root| {
        if log_y {
            let f = if ys.0 == ys.1 { 2.0 } else { 1.3 };
            let y = (ys.0 / f..ys.1 * f).log_scale();
            draw_lines(root, labels, &lines, regions, xs, y)
        } else {
            let ys = pad(ys, 0.05);
            draw_lines(root, labels, &lines, regions, xs, ys.0..ys.1)
        }
    })
}

/// Generic over the y axis so that the linear and the log chart share one drawing path.
fn draw_lines<Y>(
    root: &Root,
    (title, x_label, y_label): (&str, &str, &str),
    lines: &[(&str, Vec<(f64, f64)>)],
    regions: &[Region],
    xs: (f64, f64),
    y: Y,
) -> Result<(), PlotError>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let area = frame(root, title, !regions.is_empty())?;
    let mut chart = builder(&area, 70).build_cartesian_2d(xs.0..xs.1, y)?;
    shade_regions(&mut chart, regions)?;
    mesh(&mut chart).x_desc(x_label).y_desc(y_label).draw()?;
    for (i, (name, pts)) in lines.iter().enumerate() {
        let c = colour(i);
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    draw_legend(&mut chart)
}

/// Module activity over training: one row per module, a bar wherever it was the active one and a black
/// tick where it was created, over the task regions.
pub fn module_activity(
    path: &Path,
    title: &str,
    spans: &[ActivitySpan],
    created: &[(f64, usize)],
    regions: &[Region],
) -> Result<(), PlotError> {
    let spans: Vec<_> = spans
        .iter()
        .filter(|s| s.start.is_finite() && s.end.is_finite())
        .collect();
    let created: Vec<_> = created.iter().filter(|c| c.0.is_finite()).collect();
    let steps = spans
        .iter()
        .flat_map(|s| [s.start, s.end])
        .chain(created.iter().map(|c| c.0));
    let xs = bounds(steps).ok_or(PlotError::Empty)?;
    let xs = pad(region_bounds(regions).map_or(xs, |r| union(xs, r)), 0.0);
    let rows = spans
        .iter()
        .map(|s| s.module)
        .chain(created.iter().map(|c| c.1))
        .max()
        .map_or(1, |m| m + 1);
    let height = u32::try_from(130 + 36 * rows).unwrap_or(u32::MAX).max(300);
    render(path, (900, height), |root| {
        let area = frame(root, title, !regions.is_empty())?;
        let mut chart = builder(&area, 90).build_cartesian_2d(xs.0..xs.1, -0.5..rows as f64 - 0.5)?;
        shade_regions(&mut chart, regions)?;
        // With `rows` labels over a range `rows` wide, plotters picks a tick step of exactly 1.
        let row_label = |v: &f64| on_integer(*v).map(|r| format!("module {r}")).unwrap_or_default();
        mesh(&mut chart)
            .x_desc("timestep (black tick: module created)")
            .y_labels(rows)
            .y_label_formatter(&row_label)
            .disable_y_mesh()
            .draw()?;
        chart.draw_series(spans.iter().map(|s| {
            let m = s.module as f64;
            Rectangle::new([(s.start, m - 0.3), (s.end, m + 0.3)], colour(s.module).filled())
        }))?;
        chart.draw_series(created.iter().map(|&&(step, m)| {
            let m = m as f64;
            PathElement::new([(step, m - 0.42), (step, m + 0.42)], BLACK.stroke_width(3))
        }))?;
        Ok(())
    })
}

/// Grouped bar chart: one cluster per category, one bar per group member; `None` leaves a gap.
pub fn grouped_bars(
    path: &Path,
    title: &str,
    y_label: &str,
    categories: &[String],
    groups: &[(String, Vec<Option<f64>>)],
) -> Result<(), PlotError> {
    let n = categories.len();
    let value = |v: &Option<f64>| v.filter(|v| v.is_finite());
    // Values past the last category have no slot on the axis, so they are ignored.
    let values = groups
        .iter()
        .flat_map(|(_, vs)| vs.iter().take(n).filter_map(value));
    // Bars grow from zero, so zero is always on the axis.
    let (lo, hi) = union(bounds(values).ok_or(PlotError::Empty)?, (0.0, 0.0));
    let (p_lo, p_hi) = pad((lo, hi), 0.1);
    let (y_lo, y_hi) = (
        if lo < 0.0 { p_lo } else { 0.0 },
        if hi > 0.0 || lo == 0.0 { p_hi } else { 0.0 },
    );
    let width = 0.8 / groups.len() as f64;
    render(path, WIDE, |root| {
        let area = frame(root, title, false)?;
        let mut chart = builder(&area, 70).build_cartesian_2d(-0.5..n as f64 - 0.5, y_lo..y_hi)?;
        let cat_label = |v: &f64| {
            on_integer(*v)
                .and_then(|i| categories.get(i).cloned())
                .unwrap_or_default()
        };
        mesh(&mut chart)
            .x_labels(n)
            .x_label_formatter(&cat_label)
            .disable_x_mesh()
            .y_desc(y_label)
            .draw()?;
        for (g, (name, vs)) in groups.iter().enumerate() {
            let c = colour(g);
            let bars = vs.iter().take(n).enumerate().filter_map(|(i, v)| {
                let x0 = i as f64 - 0.4 + g as f64 * width;
                value(v).map(|v| Rectangle::new([(x0, 0.0), (x0 + width * 0.92, v)], c.filled()))
            });
            chart
                .draw_series(bars)?
                .label(name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
        }
        let zero = PathElement::new([(-0.5, 0.0), (n as f64 - 0.5, 0.0)], BLACK.stroke_width(1));
        chart.draw_series([zero])?;
        draw_legend(&mut chart)
    })
}

type Root<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type Chart<'a, 'b, Y> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, Y>>;

/// Renders into memory first, so a drawing failure never leaves a half-written file behind.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Root) -> Result<(), PlotError>,
) -> Result<(), PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
    }
    write_atomic(path, svg.as_bytes())
}

/// A viewer polling the file, or a crash mid-write, must never meet a truncated SVG: hence tmp + rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    let mut tmp = OsString::from(path.as_os_str());
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let io_err = |source| {
        let path = path.to_path_buf();
        PlotError::Io { path, source }
    };
    fs::write(&tmp, bytes).map_err(io_err)?;
    fs::rename(&tmp, path).map_err(|e| {
        let _ = fs::remove_file(&tmp);
        io_err(e)
    })
}

/// Carves off the title and, for region labels, a strip above the plot where they clear data and legend.
fn frame<'b>(root: &Root<'b>, title: &str, strip: bool) -> Result<Root<'b>, PlotError> {
    let area = root.margin(10, 0, 0, 0).titled(title, (FONT, 22))?;
    Ok(if strip { area.split_vertically(18).1 } else { area })
}

fn builder<'a, 'b>(area: &'a Root<'b>, y_area: u32) -> ChartBuilder<'a, 'b, SVGBackend<'b>> {
    let mut b = ChartBuilder::on(area);
    b.margin(12)
        .margin_top(4)
        .x_label_area_size(50)
        .y_label_area_size(y_area);
    b
}

fn mesh<'a, 'b: 'a, 'c, Y>(
    chart: &'c mut Chart<'a, 'b, Y>,
) -> MeshStyle<'a, 'c, RangedCoordf64, Y, SVGBackend<'b>>
where
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut m = chart.configure_mesh();
    m.label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .light_line_style(TRANSPARENT);
    m.x_label_formatter(&tick).y_label_formatter(&tick);
    m
}

fn shade_regions<Y: Ranged<ValueType = f64>>(
    chart: &mut Chart<'_, '_, Y>,
    regions: &[Region],
) -> Result<(), PlotError> {
    let (y_lo, y_hi) = (chart.y_range().start, chart.y_range().end);
    let regions: Vec<_> = regions
        .iter()
        .filter(|r| r.start.is_finite() && r.end.is_finite())
        .collect();
    let shade = |(i, r): (usize, &&Region)| {
        Rectangle::new([(r.start, y_lo), (r.end, y_hi)], REGION_SHADES[i % 2].filled())
    };
    chart.draw_series(regions.iter().enumerate().map(shade))?;
    let style = TextStyle::from((FONT, 13)).color(&RGBColor(70, 70, 70));
    chart.draw_series(regions.iter().map(|r| {
        EmptyElement::at((r.start.min(r.end), y_hi)) + Text::new(r.label.clone(), (3, -16), style.clone())
    }))?;
    Ok(())
}

fn draw_legend<'a, 'b: 'a, Y: Ranged<ValueType = f64>>(
    chart: &mut Chart<'a, 'b, Y>,
) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .label_font((FONT, 14))
        .draw()?;
    Ok(())
}

/// Plotters' default tick text reads "1000.0" and "-0.0"; plain numbers read better. Step counts stay
/// plain up to 10^7 so one axis does not mix "800000" with "1e6".
fn tick(v: &f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        return "0".into();
    }
    if !(1e-3..1e7).contains(&a) {
        return format!("{v:.1e}").replace(".0e", "e");
    }
    format!("{v:.3}")
        .trim_end_matches('0')
        .trim_end_matches('.')
        .to_string()
}

/// Tick positions come out of float arithmetic, so "is this row/category i" needs a tolerance.
fn on_integer(v: f64) -> Option<usize> {
    let r = v.round();
    ((v - r).abs() < 1e-6 && r >= 0.0).then_some(r as usize)
}

fn bounds(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.filter(|v| v.is_finite()).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

fn region_bounds(regions: &[Region]) -> Option<(f64, f64)> {
    bounds(regions.iter().flat_map(|r| [r.start, r.end]))
}

fn union(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    (a.0.min(b.0), a.1.max(b.1))
}

/// Widens by `frac` of the span, and gives a single value some room, since plotters needs lo < hi.
fn pad((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let single = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
    let d = if hi > lo { (hi - lo) * frac } else { single };
    (lo - d, hi + d)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    const NAN: f64 = f64::NAN;

    /// A fresh folder per test, so that parallel tests never see each other's files.
    fn temp_dir() -> PathBuf {
        static N: AtomicUsize = AtomicUsize::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("saner-plots-{}-{n}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn check_svg(path: &Path, texts: &[&str]) -> String {
        let svg = fs::read_to_string(path).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        let tmp = PathBuf::from(format!("{}.tmp", path.display()));
        assert!(!tmp.exists(), "temporary file left behind");
        for text in texts {
            assert!(svg.contains(text), "missing {text:?}");
        }
        svg
    }

    fn is_empty(result: Result<(), PlotError>) -> bool {
        matches!(result, Err(PlotError::Empty))
    }

    fn series(name: &str, points: &[(f64, f64)]) -> Series {
        let (name, points) = (name.into(), points.to_vec());
        Series { name, points }
    }

    fn region(label: &str, start: f64, end: f64) -> Region {
        let label = label.into();
        Region { label, start, end }
    }

    /// The line chart with fixed texts: "Return − baseline", "step", "return".
    fn line(path: &Path, series: &[Series], log_y: bool) -> Result<(), PlotError> {
        let regions = [region("task 1", 0.0, 2e3), region("task 2: bottle", 2e3, 4e3)];
        let (title, x, y) = ("Return − baseline", "step", "return");
        line_chart(path, title, x, y, series, &regions, log_y)
    }

    #[test]
    fn line_chart_shows_its_texts_and_skips_non_finite_points() {
        let dir = temp_dir();
        let path = dir.join("reward.svg");
        let a = [(0.0, 1.0), (1e3, NAN), (2e3, 3.0), (f64::INFINITY, 2.0)];
        let a = series("CLEAR", &a);
        let b = series("SANER ΔR", &[(0.0, -1.0), (4e3, 2.5)]);
        line(&path, &[a, b], false).unwrap();
        let svg = check_svg(&path, &["Return − baseline", "step", "return", "CLEAR"]);
        assert!(svg.contains("SANER ΔR") && svg.contains("task 2: bottle"));
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        let empty = dir.join("empty.svg");
        let all_nan = series("a", &[(NAN, 1.0), (1.0, NAN)]);
        assert!(is_empty(line(&empty, &[all_nan], false)));
        assert!(is_empty(line(&empty, &[], false)));
        assert!(!empty.exists());
        fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn log_y_drops_non_positive_values() {
        let dir = temp_dir();
        let path = dir.join("loss.svg");
        let loss = series("loss", &[(0.0, 0.0), (1.0, -3.0), (2.0, 0.1), (3.0, 1e-3)]);
        line(&path, &[loss], true).unwrap();
        let svg = check_svg(&path, &["loss"]);
        let polyline = svg.lines().find(|l| l.starts_with("<polyline")).unwrap();
        let points = polyline.split('"').skip_while(|a| !a.ends_with("points=")).nth(1);
        assert_eq!(points.unwrap().split_whitespace().count(), 2, "{polyline}");
        let non_positive = series("loss", &[(0.0, 0.0), (1.0, -1.0)]);
        assert!(is_empty(line(&path, &[non_positive], true)));
        for log_y in [false, true] {
            line(&path, &[series("one point", &[(5.0, 5.0)])], log_y).unwrap();
            check_svg(&path, &["one point"]);
        }
        fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn module_activity_has_a_row_per_module_and_grows_with_them() {
        let dir = temp_dir();
        let path = dir.join("modules.svg");
        let span = |module, start, end| ActivitySpan { module, start, end };
        let mut spans = vec![span(0, 0.0, 15.0), span(1, 15.0, 26.0)];
        spans.extend([span(0, 26.0, 30.0), span(2, 30.0, NAN)]);
        let created = [(0.0, 0), (15.0, 1), (30.0, 2)];
        module_activity(
            &path,
            "Module activity",
            &spans,
            &created,
            &[region("task 1", 0.0, 20.0)],
        )
        .unwrap();
        let svg = check_svg(
            &path,
            &["Module activity", "module 0", "module 2", "module created"],
        );
        assert!(svg.starts_with("<svg width=\"900\" height=\"300\"") && svg.contains("task 1"));
        assert!(is_empty(module_activity(
            &path,
            "t",
            &spans[3..],
            &[(NAN, 0)],
            &[]
        )));
        let many: Vec<_> = (0..12).map(|m| span(m, m as f64, m as f64 + 1.0)).collect();
        module_activity(&path, "Many", &many, &[], &[]).unwrap();
        check_svg(&path, &["<svg width=\"900\" height=\"562\"", "module 11"]);
        fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn grouped_bars_take_negative_and_missing_values() {
        let dir = temp_dir();
        let path = dir.join("metrics.svg");
        let cats = ["R_final", "ΔR", "ZSFT", "−F", "−I"].map(String::from);
        let clear = vec![Some(0.8), Some(-0.2), None, Some(-0.5), Some(NAN)];
        let saner = vec![Some(0.9), Some(0.3), Some(0.1), Some(-0.1), Some(0.0)];
        let groups = [("CLEAR".into(), clear), ("SANER".into(), saner)];
        grouped_bars(&path, "Metrics", "value", &cats, &groups).unwrap();
        let svg = check_svg(&path, &["Metrics", "value", "CLEAR", "SANER", "R_final"]);
        assert!(["ΔR", "ZSFT", "−F", "−I"].iter().all(|c| svg.contains(c)));
        // CLEAR: three finite bars plus its legend swatch; the None and the NaN draw nothing.
        assert_eq!(svg.matches("fill=\"#0072B2\"").count(), 4);
        let missing = [("CLEAR".into(), vec![None, Some(NAN)])];
        assert!(is_empty(grouped_bars(&path, "M", "v", &cats, &missing)));
        let zeros = [("CLEAR".into(), vec![Some(0.0)])];
        grouped_bars(&path, "Zeros", "value", &cats, &zeros).unwrap();
        fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn missing_folder_is_an_io_error_naming_the_path() {
        let dir = temp_dir();
        let path = dir.join("no-such-folder").join("plot.svg");
        let err = line(&path, &[series("a", &[(0.0, 1.0)])], false).unwrap_err();
        assert!(
            matches!(&err, PlotError::Io { path: p, .. } if p == &path),
            "{err:?}"
        );
        assert!(err.to_string().contains("no-such-folder/plot.svg"), "{err}");
        fs::remove_dir_all(dir).unwrap();
    }
}
