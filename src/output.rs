//! Output without dependencies: CSV time series, VTU particle snapshots with a `.pvd`
//! series (ParaView opens both), and a small SVG line plot.

use crate::error::Result;
use crate::particles::ParticleStorage;
use crate::space::{Space, Vector};
use std::fmt::{Display, Write as _};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A CSV table built row by row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CsvTable {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl CsvTable {
    /// A table with these column names.
    pub fn new(header: &[&str]) -> Self {
        Self {
            header: header.iter().map(|s| s.to_string()).collect(),
            rows: vec![],
        }
    }
    /// Appends a row (fields formatted with `Display`; commas and quotes are quoted).
    pub fn row<I, D>(&mut self, fields: I)
    where
        I: IntoIterator<Item = D>,
        D: Display,
    {
        self.rows
            .push(fields.into_iter().map(|f| f.to_string()).collect());
    }
    /// The column names.
    pub fn header(&self) -> &[String] {
        &self.header
    }
    /// The fields of column `k`, row by row, as written (empty when `k` is out of range).
    pub fn column(&self, k: usize) -> impl Iterator<Item = &str> + '_ {
        self.rows
            .iter()
            .filter_map(move |r| r.get(k).map(String::as_str))
    }
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }
    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
    /// The CSV text.
    pub fn to_csv(&self) -> String {
        let quote = |s: &String| {
            if s.contains([',', '"', '\n']) {
                format!("\"{}\"", s.replace('"', "\"\""))
            } else {
                s.clone()
            }
        };
        let mut out = String::new();
        for line in std::iter::once(&self.header).chain(self.rows.iter()) {
            out.push_str(&line.iter().map(quote).collect::<Vec<_>>().join(","));
            out.push('\n');
        }
        out
    }
    /// Writes the table to `path` (parent directories created).
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        write_file(path.as_ref(), self.to_csv().as_bytes())
    }
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(crate::error::io_at(dir))?;
        }
    }
    let mut f =
        std::io::BufWriter::new(std::fs::File::create(path).map_err(crate::error::io_at(path))?);
    f.write_all(bytes)
        .and_then(|()| f.flush())
        .map_err(crate::error::io_at(path))
}

/// VTU (VTK XML unstructured grid, ASCII) text of a particle snapshot, disks or spheres:
/// one vertex per particle with point data `radius`, `velocity` (3 components; z = 0 in
/// 2D), `coordination` and `group`. In ParaView, apply a Glyph filter (sphere, scale by
/// `radius`).
pub fn vtu_string<S: Space, T: ParticleStorage<S> + ?Sized>(p: &T, coordination: &[u32]) -> String {
    // Three components; those beyond the dimension are 0.
    let xyz = |s: &mut String, v: S::Vector| {
        let c = |k: usize| {
            if k < S::DIM {
                format!("{:e}", v.get(k))
            } else {
                "0".to_string()
            }
        };
        let _ = writeln!(s, "{} {} {}", c(0), c(1), c(2));
    };
    let n = p.len();
    let mut s = String::with_capacity(120 * n + 1024);
    let _ = write!(
        s,
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n\
         <UnstructuredGrid>\n<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n\
         <PointData Scalars=\"radius\" Vectors=\"velocity\">\n<DataArray type=\"Float64\" Name=\"radius\" format=\"ascii\">\n"
    );
    for r in p.radii() {
        let _ = writeln!(s, "{r:e}");
    }
    s.push_str("</DataArray>\n<DataArray type=\"Float64\" Name=\"velocity\" NumberOfComponents=\"3\" format=\"ascii\">\n");
    for v in p.velocities() {
        xyz(&mut s, *v);
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int32\" Name=\"coordination\" format=\"ascii\">\n");
    for i in 0..n {
        let _ = writeln!(s, "{}", coordination.get(i).copied().unwrap_or(0));
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int32\" Name=\"group\" format=\"ascii\">\n");
    for g in p.groups() {
        let _ = writeln!(s, "{}", g.index());
    }
    s.push_str("</DataArray>\n</PointData>\n<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n");
    for x in p.positions() {
        xyz(&mut s, *x);
    }
    s.push_str("</DataArray>\n</Points>\n<Cells>\n<DataArray type=\"Int32\" Name=\"connectivity\" format=\"ascii\">\n");
    for i in 0..n {
        let _ = writeln!(s, "{i}");
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int32\" Name=\"offsets\" format=\"ascii\">\n");
    for i in 0..n {
        let _ = writeln!(s, "{}", i + 1);
    }
    s.push_str("</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n");
    for _ in 0..n {
        s.push_str("1\n");
    }
    s.push_str("</DataArray>\n</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
    s
}

/// A series of VTU snapshots and the `.pvd` collection that indexes them by time.
#[derive(Debug, Clone)]
pub struct PvdSeries {
    dir: PathBuf,
    stem: String,
    entries: Vec<(f64, String)>,
}

impl PvdSeries {
    /// Snapshots `dir/stem_NNNNN.vtu` indexed by `dir/stem.pvd`.
    pub fn new(dir: impl Into<PathBuf>, stem: &str) -> Self {
        Self {
            dir: dir.into(),
            stem: stem.to_string(),
            entries: vec![],
        }
    }
    /// The snapshots so far: time (s) and file name, in order.
    pub fn entries(&self) -> &[(f64, String)] {
        &self.entries
    }
    /// Continues a series whose snapshots so far are `entries` (as [`Self::entries`]
    /// returned them, e.g. saved with a checkpoint): the next snapshot takes the next
    /// number and the index lists them all.
    pub fn resume_from(&mut self, entries: Vec<(f64, String)>) {
        self.entries = entries;
    }
    /// Writes one snapshot at time `time` (s) and rewrites the `.pvd` index.
    pub fn write<S: Space, T: ParticleStorage<S> + ?Sized>(
        &mut self,
        time: f64,
        p: &T,
        coordination: &[u32],
    ) -> Result<PathBuf> {
        let name = format!("{}_{:05}.vtu", self.stem, self.entries.len());
        let path = self.dir.join(&name);
        write_file(&path, vtu_string(p, coordination).as_bytes())?;
        self.entries.push((time, name));
        let mut pvd = String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n");
        for (t, f) in &self.entries {
            let _ = writeln!(pvd, "<DataSet timestep=\"{t:e}\" part=\"0\" file=\"{f}\"/>");
        }
        pvd.push_str("</Collection>\n</VTKFile>\n");
        write_file(&self.dir.join(format!("{}.pvd", self.stem)), pvd.as_bytes())?;
        Ok(path)
    }
}

/// One curve of an [`SvgPlot`].
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Stroke colour (SVG colour string).
    pub color: String,
    /// Dashed line.
    pub dashed: bool,
    /// Points `(x, y)`.
    pub points: Vec<(f64, f64)>,
}

/// A minimal SVG line plot: axes with ticks, curves, legend.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SvgPlot {
    /// Title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Curves.
    pub series: Vec<Series>,
    /// Log scale on x.
    pub log_x: bool,
    /// Log scale on y.
    pub log_y: bool,
}

fn nice_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-300);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = vec![];
    while t <= hi + 1e-9 * step {
        // Round away the accumulated binary error (1.5999999999999999 -> 1.6).
        let r = (t / step).round() * step;
        let digits = (-step.log10().floor()).max(0.0) as i32 + 1;
        let scale = 10f64.powi(digits);
        out.push(if r.abs() < 1e-12 * step {
            0.0
        } else {
            (r * scale).round() / scale
        });
        t += step;
    }
    out
}

impl SvgPlot {
    /// The SVG text: a 530 x 400 px plot area, the legend to its right as wide as its
    /// longest label needs (every series listed, the image as tall as the list needs).
    pub fn to_svg(&self) -> String {
        let longest = self.series.iter().map(|s| s.label.chars().count()).max();
        // 13 px sans-serif: at most about 7.5 px a character.
        let mr = (56.0 + 7.5 * longest.unwrap_or(0) as f64 + 14.0).max(190.0);
        let (ml, mt, mb) = (80.0, 40.0, 60.0);
        let legend = mt + 30.0 + 22.0 * self.series.len() as f64;
        let (w, h) = (ml + 530.0 + mr, (mt + 400.0 + mb).max(legend));
        let tx = |v: f64| if self.log_x { v.log10() } else { v };
        let ty = |v: f64| if self.log_y { v.log10() } else { v };
        let pts: Vec<(f64, f64)> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|&(x, y)| (tx(x), ty(y))))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in &pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if pts.is_empty() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if x1 - x0 < 1e-12 {
            x1 = x0 + 1.0;
        }
        if y1 - y0 < 1e-12 {
            y1 = y0 + 1.0;
        }
        let pad = 0.05 * (y1 - y0);
        let (y0, y1) = (y0 - pad, y1 + pad);
        let px = |x: f64| ml + (x - x0) / (x1 - x0) * (w - ml - mr);
        let py = |y: f64| h - mb - (y - y0) / (y1 - y0) * (h - mt - mb);
        let mut s = String::new();
        let _ = writeln!(s, "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"13\">");
        let _ = writeln!(s, "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>");
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"24\" text-anchor=\"middle\" font-size=\"16\">{}</text>",
            (ml + w - mr) / 2.0,
            esc(&self.title)
        );
        let _ = writeln!(s, "<rect x=\"{ml}\" y=\"{mt}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"black\"/>", w - ml - mr, h - mt - mb);
        let label = |v: f64, log: bool| {
            if log {
                format!("{:.3}", 10f64.powf(v))
            } else {
                format!("{v}")
            }
        };
        for t in nice_ticks(x0, x1) {
            let _ = writeln!(s, "<line x1=\"{0}\" y1=\"{1}\" x2=\"{0}\" y2=\"{2}\" stroke=\"#ddd\"/><text x=\"{0}\" y=\"{3}\" text-anchor=\"middle\">{4}</text>", px(t), mt, h - mb, h - mb + 18.0, trim(&label(t, self.log_x)));
        }
        for t in nice_ticks(y0, y1) {
            let _ = writeln!(s, "<line x1=\"{1}\" y1=\"{0}\" x2=\"{2}\" y2=\"{0}\" stroke=\"#ddd\"/><text x=\"{3}\" y=\"{4}\" text-anchor=\"end\">{5}</text>", py(t), ml, w - mr, ml - 6.0, py(t) + 4.0, trim(&label(t, self.log_y)));
        }
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            (ml + w - mr) / 2.0,
            h - 15.0,
            esc(&self.x_label)
        );
        let _ = writeln!(
            s,
            "<text transform=\"translate(20,{}) rotate(-90)\" text-anchor=\"middle\">{}</text>",
            (mt + h - mb) / 2.0,
            esc(&self.y_label)
        );
        for (k, se) in self.series.iter().enumerate() {
            let path: Vec<String> = se
                .points
                .iter()
                .map(|&(x, y)| (tx(x), ty(y)))
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|(x, y)| format!("{:.2},{:.2}", px(x), py(y)))
                .collect();
            let dash = if se.dashed {
                " stroke-dasharray=\"6,4\""
            } else {
                ""
            };
            let _ = writeln!(
                s,
                "<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"2\"{dash} points=\"{}\"/>",
                esc(&se.color),
                path.join(" ")
            );
            let ly = mt + 20.0 + 22.0 * k as f64;
            let _ = writeln!(s, "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"{3}\" stroke-width=\"2\"{dash}/><text x=\"{4}\" y=\"{5}\">{6}</text>", w - mr + 10.0, ly, w - mr + 40.0, esc(&se.color), w - mr + 46.0, ly + 4.0, esc(&se.label));
        }
        s.push_str("</svg>\n");
        s
    }

    /// Writes the SVG to `path`.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        write_file(path.as_ref(), self.to_svg().as_bytes())
    }
}

fn trim(s: &str) -> String {
    if s.contains('.') && !s.contains('e') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s.to_string()
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particles::{Group, Particles};
    use glam::DVec2;

    #[test]
    fn csv_quotes() {
        let mut t = CsvTable::new(&["a", "b"]);
        t.row(["x,y", "1"]);
        assert_eq!(t.to_csv(), "a,b\n\"x,y\",1\n");
    }

    #[test]
    fn vtu_has_every_point() {
        let p = Particles::uniform(
            vec![DVec2::ZERO, DVec2::X * 3.0],
            0.5,
            1.0,
            vec![Group::Free; 2],
        )
        .unwrap();
        let s = vtu_string(&p, &[0, 0]);
        assert!(s.contains("NumberOfPoints=\"2\""));
        assert!(s.contains("3e0 0e0 0"));
        assert_eq!(
            s.matches("<DataArray").count(),
            s.matches("</DataArray>").count()
        );
    }

    #[test]
    fn svg_renders() {
        let p = SvgPlot {
            title: "t".into(),
            series: vec![Series {
                label: "a<b".into(),
                color: "red".into(),
                dashed: false,
                points: vec![(0.0, 1.0), (1.0, 2.0)],
            }],
            ..Default::default()
        };
        let s = p.to_svg();
        assert!(s.starts_with("<svg") && s.contains("polyline") && s.contains("a&lt;b"));
    }

    /// The legend fits: every label's estimated right end (7.5 px a character at 13 px)
    /// lies inside the image, however long, and every series is listed however many.
    #[test]
    fn svg_legend_fits_every_label() {
        let series: Vec<Series> = (0..30)
            .map(|k| Series {
                label: format!("relaxed-tangential compression {k}"),
                color: "red".into(),
                dashed: false,
                points: vec![(0.0, k as f64), (1.0, 2.0)],
            })
            .collect();
        let s = SvgPlot {
            series,
            ..Default::default()
        }
        .to_svg();
        let attr = |tag: &str, name: &str| -> f64 {
            let i = tag.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
            tag[i..].split('"').next().unwrap().parse().unwrap()
        };
        let head = s.lines().next().unwrap();
        let (w, h) = (attr(head, "width"), attr(head, "height"));
        let mut listed = 0;
        for line in s.lines().filter(|l| l.contains("relaxed-tangential")) {
            let text = &line[line.find("<text").unwrap()..];
            let label = text.split('>').nth(1).unwrap().split('<').next().unwrap();
            let right = attr(text, "x") + 7.5 * label.chars().count() as f64;
            assert!(right <= w, "{label}: {right} > {w}");
            assert!(attr(text, "y") <= h);
            listed += 1;
        }
        assert_eq!(listed, 30);
    }
}
