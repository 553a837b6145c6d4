//! `float calibrate`: the PSD calibration, from measured points or from the emulated
//! procedure, and its file.
//!
//! On the testbed a user places a light bulb at known positions of the granite table and
//! records the four electrode voltages at each; [`fit_from_csv`] fits the calibration
//! ([`Calibration::fit`], a cubic in the detector ratios) to such a table of rows
//! `x,y,v1,v2,v3,v4` (position in F in metres, then the voltages `[x1, x2, y1, y2]` in
//! volts). [`synthesize`] emulates that procedure through the plant's optics
//! ([`PsdOptics`]) with its electrode noise (seeded): a grid of known positions over the
//! granite, each measured [`Procedure::samples`] times and averaged. [`write()`] and
//! [`read`] store the calibration as TOML.
//!
//! Errors name the file (and the line for a CSV row); [`CalibrateError::is_bad_input`]
//! tells a bad file (exit code 2) from an I/O failure (exit code 1).

use std::fmt;
use std::path::{Path, PathBuf};

use float_shared::model::Granite;
use float_shared::psd::{Calibration, PsdOptics};
use float_shared::rig::RigConfig;
use glam::DVec2;

/// Why a calibration cannot be read, fitted or written.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrateError {
    /// A file could not be read or written.
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        msg: String,
    },
    /// A CSV row is malformed.
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// The file as a whole is unusable (TOML syntax, missing key, too few points...).
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
}

impl CalibrateError {
    /// Whether the error is the input's fault (exit code 2) rather than the system's (1).
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, CalibrateError::Io { .. })
    }
}

impl fmt::Display for CalibrateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CalibrateError::Io { path, msg } => write!(f, "{}: {msg}", path.display()),
            CalibrateError::Line { path, line, msg } => {
                write!(f, "{}:{line}: {msg}", path.display())
            }
            CalibrateError::Invalid { path, msg } => write!(f, "{}: {msg}", path.display()),
        }
    }
}

impl std::error::Error for CalibrateError {}

/// One calibration point: the four electrode voltages and the known bulb position in F.
pub type Point = ([f32; 4], DVec2);

/// A seeded normal random number generator (splitmix64 and Box-Muller): the same seed
/// gives the same noise on every machine.
#[derive(Debug, Clone)]
pub struct Gauss {
    state: u64,
    spare: Option<f64>,
}

impl Gauss {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed ^ 0x5DEE_CE66_D1CE_4E5B,
            spare: None,
        }
    }

    /// A uniform number in `(0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// A standard normal number.
    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

/// The point of the table on the optical axis: the optics' `center`, or the granite's
/// centre.
pub fn psd_center(optics: &PsdOptics, granite: &Granite) -> DVec2 {
    optics
        .center
        .map(|[x, y]| DVec2::new(x, y))
        .unwrap_or((granite.min + granite.max) * 0.5)
}

/// One reading of a bulb at `p` (in F) through the optics: the electrode voltages with
/// their noise, as the detector's electronics give them (f32), or `None` when the spot is
/// off the detector.
pub fn measure(optics: &PsdOptics, center: DVec2, p: DVec2, noise: &mut Gauss) -> Option<[f32; 4]> {
    let s = optics.detector(center, p)?;
    let v = optics.volts(s);
    Some(v.map(|x| (x + optics.noise * noise.normal()) as f32))
}

/// The emulated calibration procedure.
#[derive(Debug, Clone, PartialEq)]
pub struct Procedure {
    /// Grid spacing of the known positions (m). Default 0.1.
    pub spacing: f64,
    /// Distance kept from the granite's edges (m). Default 0.05.
    pub margin: f64,
    /// Readings averaged at each position. Default 400.
    pub samples: usize,
}

impl Default for Procedure {
    fn default() -> Self {
        Self {
            spacing: 0.1,
            margin: 0.05,
            samples: 400,
        }
    }
}

/// The calibration procedure a user follows on the testbed, emulated with the rig's PSD
/// optics and noise (seeded by `rig.seed`) and the default [`Procedure`].
pub fn synthesize(rig: &RigConfig, granite: &Granite) -> Vec<Point> {
    synthesize_with(rig, granite, &Procedure::default())
}

/// [`synthesize`] with a given procedure.
pub fn synthesize_with(rig: &RigConfig, granite: &Granite, proc_: &Procedure) -> Vec<Point> {
    let optics = &rig.plant.psd;
    let center = psd_center(optics, granite);
    let mut noise = Gauss::new(rig.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0xCA11);
    let lo = granite.min + DVec2::splat(proc_.margin);
    let hi = granite.max - DVec2::splat(proc_.margin);
    let step = proc_.spacing.max(1e-3);
    let nx = ((hi.x - lo.x) / step).floor().max(0.0) as usize;
    let ny = ((hi.y - lo.y) / step).floor().max(0.0) as usize;
    let n = proc_.samples.max(1);
    let mut out = Vec::with_capacity((nx + 1) * (ny + 1));
    for i in 0..=nx {
        for j in 0..=ny {
            let p = DVec2::new(
                lo.x + (hi.x - lo.x) * i as f64 / nx.max(1) as f64,
                lo.y + (hi.y - lo.y) * j as f64 / ny.max(1) as f64,
            );
            let mut sum = [0.0f64; 4];
            let mut seen = 0usize;
            for _ in 0..n {
                if let Some(v) = measure(optics, center, p, &mut noise) {
                    for k in 0..4 {
                        sum[k] += f64::from(v[k]);
                    }
                    seen += 1;
                }
            }
            if seen == n {
                out.push((sum.map(|s| (s / n as f64) as f32), p));
            }
        }
    }
    out
}

/// Fits the calibration to points (a thin wrapper of [`Calibration::fit`] naming `path`).
pub fn fit(points: &[Point], min_sum: f64, path: &Path) -> Result<Calibration, CalibrateError> {
    Calibration::fit(points, min_sum).map_err(|e| CalibrateError::Invalid {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })
}

/// The residuals of a calibration on points: `(rms, max)` distance between the known
/// positions and the calibrated ones (m), over the points it accepts, and how many it
/// accepts.
pub fn residuals(cal: &Calibration, points: &[Point]) -> (f64, f64, usize) {
    let mut s2 = 0.0;
    let mut max: f64 = 0.0;
    let mut n = 0;
    for (v, p) in points {
        if let Some(q) = cal.position(v) {
            let d = (q - *p).length();
            s2 += d * d;
            max = max.max(d);
            n += 1;
        }
    }
    ((s2 / n.max(1) as f64).sqrt(), max, n)
}

/// Reads calibration points from a CSV file of rows `x,y,v1,v2,v3,v4`. Blank lines and
/// lines starting with `#` are skipped; a first line that is not numeric is a header.
pub fn read_points_csv(path: &Path) -> Result<Vec<Point>, CalibrateError> {
    let text = std::fs::read_to_string(path).map_err(|e| CalibrateError::Io {
        path: path.to_path_buf(),
        msg: format!("cannot read: {e}"),
    })?;
    const NAMES: [&str; 6] = ["x", "y", "v1", "v2", "v3", "v4"];
    let mut out = Vec::new();
    let mut first = true;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let is_header = first && fields.iter().any(|f| f.parse::<f64>().is_err());
        let was_first = first;
        first = false;
        if is_header
            && fields.len() == 6
            && fields
                .iter()
                .zip(NAMES)
                .all(|(f, n)| f.eq_ignore_ascii_case(n))
        {
            continue;
        }
        let err = |msg: String| CalibrateError::Line {
            path: path.to_path_buf(),
            line: i + 1,
            msg,
        };
        if fields.len() != 6 {
            return Err(err(format!(
                "expected 6 comma-separated values x,y,v1,v2,v3,v4 (got {})",
                fields.len()
            )));
        }
        let mut vals = [0.0f64; 6];
        for (k, f) in fields.iter().enumerate() {
            let v: f64 = f.parse().map_err(|_| {
                err(if was_first {
                    format!(
                        "column {} ({}): not a number: {f:?} (a header must read x,y,v1,v2,v3,v4)",
                        k + 1,
                        NAMES[k]
                    )
                } else {
                    format!("column {} ({}): not a number: {f:?}", k + 1, NAMES[k])
                })
            })?;
            if !v.is_finite() {
                return Err(err(format!(
                    "column {} ({}): must be finite (got {f})",
                    k + 1,
                    NAMES[k]
                )));
            }
            vals[k] = v;
        }
        let volts = [vals[2], vals[3], vals[4], vals[5]];
        if let Some(k) = volts.iter().position(|v| v.abs() > 1e3) {
            return Err(err(format!(
                "column {} ({}): voltage out of range (got {} V)",
                k + 3,
                NAMES[k + 2],
                volts[k]
            )));
        }
        out.push((volts.map(|v| v as f32), DVec2::new(vals[0], vals[1])));
    }
    Ok(out)
}

/// Writes calibration points as CSV (`x,y,v1,v2,v3,v4` with a header), e.g. the
/// synthesized procedure for inspection.
pub fn write_points_csv(points: &[Point], path: &Path) -> Result<(), CalibrateError> {
    let mut s = String::from("x,y,v1,v2,v3,v4\n");
    for (v, p) in points {
        s += &format!("{},{},{},{},{},{}\n", p.x, p.y, v[0], v[1], v[2], v[3]);
    }
    std::fs::write(path, s).map_err(|e| CalibrateError::Io {
        path: path.to_path_buf(),
        msg: format!("cannot write: {e}"),
    })
}

/// Smallest voltage sum of a valid spot used when a CSV gives none (the optics' default).
pub fn default_min_sum() -> f64 {
    PsdOptics::default().min_sum
}

/// Fits a calibration to the points of a CSV file (see [`read_points_csv`]), with the
/// default smallest voltage sum.
pub fn fit_from_csv(path: &Path) -> Result<Calibration, CalibrateError> {
    fit_from_csv_with(path, default_min_sum())
}

/// [`fit_from_csv`] with a given smallest voltage sum of a valid spot (V).
pub fn fit_from_csv_with(path: &Path, min_sum: f64) -> Result<Calibration, CalibrateError> {
    let pts = read_points_csv(path)?;
    fit(&pts, min_sum, path)
}

/// Writes a calibration as TOML.
pub fn write(cal: &Calibration, path: &Path) -> Result<(), CalibrateError> {
    let body = toml::to_string(cal).map_err(|e| CalibrateError::Invalid {
        path: path.to_path_buf(),
        msg: format!("cannot serialize the calibration: {e}"),
    })?;
    let text = format!(
        "# PSD calibration: table position (m, in F) = cubic in the detector ratios u, v.\n\
         # Terms: [1, u, v, u^2, uv, v^2, u^3, u^2 v, u v^2, v^3]. Written by float calibrate.\n\
         {body}"
    );
    std::fs::write(path, text).map_err(|e| CalibrateError::Io {
        path: path.to_path_buf(),
        msg: format!("cannot write: {e}"),
    })
}

/// Reads a calibration written by [`write()`] and checks it.
pub fn read(path: &Path) -> Result<Calibration, CalibrateError> {
    let text = std::fs::read_to_string(path).map_err(|e| CalibrateError::Io {
        path: path.to_path_buf(),
        msg: format!("cannot read: {e}"),
    })?;
    parse(&text, path)
}

/// Parses and checks calibration text; `path` names it in messages.
pub fn parse(text: &str, path: &Path) -> Result<Calibration, CalibrateError> {
    let invalid = |msg: String| CalibrateError::Invalid {
        path: path.to_path_buf(),
        msg,
    };
    let cal: Calibration =
        toml::from_str(text).map_err(|e| invalid(float_shared::tomlpath::describe(text, &e)))?;
    for (name, c) in [("cx", &cal.cx), ("cy", &cal.cy)] {
        if let Some(i) = c.iter().position(|v| !v.is_finite()) {
            return Err(invalid(format!(
                "{name}[{i}]: must be finite (got {})",
                c[i]
            )));
        }
    }
    if !cal.min_sum.is_finite() || cal.min_sum < 0.0 {
        return Err(invalid(format!(
            "min_sum: must be finite and >= 0 (got {})",
            cal.min_sum
        )));
    }
    if !cal.rms.is_finite() || cal.rms < 0.0 {
        return Err(invalid(format!(
            "rms: must be finite and >= 0 (got {})",
            cal.rms
        )));
    }
    if cal.scale() <= 0.0 {
        return Err(invalid(
            "the linear terms are zero: not a calibration".to_string(),
        ));
    }
    Ok(cal)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const SHIPPED: &str = include_str!("../../../config/psd_calibration.toml");

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

        /// Untrusted input: arbitrary text and edits of the shipped file give a valid
        /// calibration or an error naming the file, never a panic.
        #[test]
        fn calibration_files_never_panic(
            text in "\\PC{0,300}",
            cuts in proptest::collection::vec((0usize..SHIPPED.len(), 0usize..30, "\\PC{0,10}"), 1..4)
        ) {
            let _ = parse(&text, Path::new("fuzz.toml"));
            let mut s = SHIPPED.to_string();
            for (at, len, with) in cuts {
                let mut a = at.min(s.len());
                while !s.is_char_boundary(a) { a -= 1; }
                let mut b = (a + len).min(s.len());
                while !s.is_char_boundary(b) { b -= 1; }
                s.replace_range(a..b, &with);
            }
            if let Err(e) = parse(&s, Path::new("edited.toml")) {
                prop_assert!(e.to_string().contains("edited.toml"), "{}", e);
            }
        }
    }

    fn granite() -> Granite {
        Granite {
            min: DVec2::ZERO,
            max: DVec2::new(3.6, 2.4),
        }
    }

    fn rig() -> RigConfig {
        toml::from_str("").unwrap()
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("float-calibrate-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    #[test]
    fn the_noise_is_seeded_and_normal() {
        let mut a = Gauss::new(7);
        let mut b = Gauss::new(7);
        let xs: Vec<f64> = (0..20000).map(|_| a.normal()).collect();
        assert!(xs
            .iter()
            .zip((0..20000).map(|_| b.normal()))
            .all(|(x, y)| *x == y));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
    }

    #[test]
    fn a_synthesized_calibration_fits_below_a_tenth_of_a_millimetre() {
        let g = granite();
        let r = rig();
        let pts = synthesize(&r, &g);
        assert!(pts.len() > 500, "{} points", pts.len());
        let cal = Calibration::fit(&pts, r.plant.psd.min_sum).unwrap();
        // Against noise-free readings at off-grid points: the calibration's own error.
        let optics = &r.plant.psd;
        let c = psd_center(optics, &g);
        let mut s2 = 0.0;
        let mut worst: f64 = 0.0;
        let n = 400;
        for k in 0..n {
            let p = DVec2::new(
                0.07 + 3.46 * ((k * 37) % n) as f64 / n as f64,
                0.07 + 2.26 * k as f64 / n as f64,
            );
            let v = optics
                .volts(optics.detector(c, p).unwrap())
                .map(|x| x as f32);
            let d = (cal.position(&v).unwrap() - p).length();
            s2 += d * d;
            worst = worst.max(d);
        }
        let rms = (s2 / n as f64).sqrt();
        println!(
            "calibration: {} points, fit rms {:.4} mm; off-grid truth rms {:.4} mm, max {:.4} mm",
            pts.len(),
            cal.rms * 1e3,
            rms * 1e3,
            worst * 1e3
        );
        assert!(cal.rms < 1e-4, "fit residual {} m", cal.rms);
        assert!(rms < 1e-4, "off-grid rms {rms} m");
        assert!(worst < 3e-4, "off-grid max {worst} m");
    }

    #[test]
    fn csv_round_trip_and_toml_round_trip() {
        let g = granite();
        let r = rig();
        let pts = synthesize_with(
            &r,
            &g,
            &Procedure {
                spacing: 0.3,
                samples: 50,
                ..Procedure::default()
            },
        );
        let csv = tmp("points.csv");
        write_points_csv(&pts, &csv).unwrap();
        let back = read_points_csv(&csv).unwrap();
        assert_eq!(back.len(), pts.len());
        let cal = fit_from_csv(&csv).unwrap();
        assert_eq!(cal, Calibration::fit(&pts, default_min_sum()).unwrap());
        let file = tmp("cal.toml");
        write(&cal, &file).unwrap();
        let cal2 = read(&file).unwrap();
        assert_eq!(cal2.points, cal.points);
        for i in 0..cal.cx.len() {
            assert!((cal2.cx[i] - cal.cx[i]).abs() <= 1e-12 * cal.cx[i].abs().max(1.0));
            assert!((cal2.cy[i] - cal.cy[i]).abs() <= 1e-12 * cal.cy[i].abs().max(1.0));
        }
    }

    #[test]
    fn a_bad_csv_line_names_the_file_and_the_line() {
        let f = tmp("bad.csv");
        std::fs::write(
            &f,
            "x,y,v1,v2,v3,v4\n0.1,0.2,1,1,1,1\n# comment\n0.3,0.4,1,1,oops,1\n",
        )
        .unwrap();
        let e = read_points_csv(&f).unwrap_err();
        let msg = e.to_string();
        println!("{msg}");
        assert!(e.is_bad_input());
        assert!(
            msg.contains("bad.csv:4:") && msg.contains("v3") && msg.contains("oops"),
            "{msg}"
        );
        std::fs::write(&f, "0.1,0.2,1,1,1\n").unwrap();
        let msg = read_points_csv(&f).unwrap_err().to_string();
        assert!(msg.contains("bad.csv:1:") && msg.contains("got 5"), "{msg}");
        std::fs::write(&f, "0.1,0.2,1,1,1,inf\n").unwrap();
        let msg = read_points_csv(&f).unwrap_err().to_string();
        assert!(
            msg.contains("bad.csv:1:") && msg.contains("finite"),
            "{msg}"
        );
        // Too few points: the file is named.
        std::fs::write(&f, "0.1,0.2,1,1,1,1\n").unwrap();
        let msg = fit_from_csv(&f).unwrap_err().to_string();
        assert!(msg.contains("bad.csv") && msg.contains("at least"), "{msg}");
        let e = fit_from_csv(Path::new("/no/such/points.csv")).unwrap_err();
        assert!(!e.is_bad_input() && e.to_string().contains("/no/such/points.csv"));
    }

    #[test]
    fn a_bad_calibration_file_is_named() {
        let f = tmp("broken.toml");
        std::fs::write(&f, "cx = [1.0]\n").unwrap();
        let msg = read(&f).unwrap_err().to_string();
        assert!(msg.contains("broken.toml"), "{msg}");
        let e = read(Path::new("/no/such/cal.toml")).unwrap_err();
        assert!(!e.is_bad_input());
    }
}
