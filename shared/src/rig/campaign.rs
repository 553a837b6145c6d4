//! A Monte-Carlo campaign's configuration (`[campaign]` of a rig file) and the rig file
//! of each of its runs.
//!
//! ```toml
//! [campaign]
//! seed = 1                    # run i draws from (seed, i): the same runs every time
//! max_wall_s = 600            # a run's wall-time limit
//!
//! [campaign.vary]             # rig-file key = distribution
//! "plant.deviation.mass_scale.robot" = { normal = [1.0, 0.02] }
//! "plant.deviation.thrust_scale" = { normal = [1.0, 0.05], count = 8 }
//! "plant.drag" = { uniform = [0.0, 0.002] }
//! "plant.tilt_deg" = { normal = [0.0, 0.002], count = 2 }
//! ```
//!
//! Each key of `vary` is a dotted path of the rig file (a key of `[plant]` is what the
//! emulated facility has and the controllers do not know; a key of `[hardware]` or of a
//! controller's section changes what they assume too). A distribution is `normal = [mean,
//! sd]` or `uniform = [low, high]`, optionally clipped to `min` / `max`; `count = n`
//! draws an array of `n` independent values (for array keys). Run `i`'s rig file is the
//! campaign's rig file with these values set, its own `seed` (the sensor noise) and
//! iceoryx2 `domain`, and every path made absolute ([`RunRig`]); the draw of a key
//! depends only on the campaign's seed, the run index and the key, so adding a key
//! leaves the others' draws unchanged.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use super::config::RigConfig;
use crate::rng::{splitmix64, NoiseRng};

/// The `[campaign]` section.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CampaignConfig {
    /// Seed of every draw. Default 1.
    #[serde(default = "d_seed")]
    pub seed: u64,
    /// A run's wall-time limit (s). Default 600.
    #[serde(default = "d_wall")]
    pub max_wall_s: f64,
    /// Runs of `float campaign` without `--runs`. Default 100.
    #[serde(default = "d_runs")]
    pub runs: usize,
    /// The rig-file keys drawn per run and their distributions.
    #[serde(default)]
    pub vary: BTreeMap<String, Draw>,
}

impl Default for CampaignConfig {
    /// The section's defaults: nothing drawn (only the sensor noise's seed varies).
    fn default() -> Self {
        Self {
            seed: d_seed(),
            max_wall_s: d_wall(),
            runs: d_runs(),
            vary: BTreeMap::new(),
        }
    }
}

fn d_seed() -> u64 {
    1
}
fn d_wall() -> f64 {
    600.0
}
fn d_runs() -> usize {
    100
}

/// A distribution of a rig-file key: exactly one of `normal` and `uniform`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Draw {
    /// `[mean, standard deviation]`.
    pub normal: Option<[f64; 2]>,
    /// `[low, high)`.
    pub uniform: Option<[f64; 2]>,
    /// Draws below this are set to it.
    pub min: Option<f64>,
    /// Draws above this are set to it.
    pub max: Option<f64>,
    /// An array of this many independent draws instead of one number.
    pub count: Option<usize>,
}

/// The most values one key may draw (`count`).
pub const MAX_COUNT: usize = 64;

/// Keys a campaign sets itself.
const OWN_KEYS: [&str; 3] = ["seed", "domain", "campaign"];

impl Draw {
    /// One value from `rng`.
    fn sample(&self, rng: &mut NoiseRng) -> f64 {
        let v = match (self.normal, self.uniform) {
            (Some([m, sd]), _) => m + sd * rng.normal(),
            (None, Some([lo, hi])) => lo + (hi - lo) * rng.uniform(),
            (None, None) => f64::NAN,
        };
        let v = self.min.map_or(v, |lo| v.max(lo));
        self.max.map_or(v, |hi| v.min(hi))
    }
}

impl CampaignConfig {
    /// Every problem of the section, as `campaign...: message`.
    pub fn validate(&self) -> Vec<String> {
        let mut out = Vec::new();
        if !self.max_wall_s.is_finite() || self.max_wall_s <= 0.0 {
            out.push(format!(
                "campaign.max_wall_s: must be finite and > 0 (got {})",
                self.max_wall_s
            ));
        }
        if self.runs == 0 {
            out.push("campaign.runs: must be >= 1".into());
        }
        for (key, d) in &self.vary {
            let at = format!("campaign.vary.{key:?}");
            let segments_ok = key
                .split('.')
                .all(|s| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'));
            if !segments_ok {
                out.push(format!(
                    "{at}: a dotted path of rig-file keys ([A-Za-z0-9_] between dots)"
                ));
                continue;
            }
            if OWN_KEYS.contains(&key.split('.').next().unwrap_or_default()) {
                out.push(format!("{at}: the campaign sets this key itself"));
            }
            let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
            match (d.normal, d.uniform) {
                (Some(_), Some(_)) | (None, None) => {
                    out.push(format!("{at}: give exactly one of normal and uniform"))
                }
                (Some(n), None) if !finite(&n) || n[1] < 0.0 => out.push(format!(
                    "{at}.normal: [mean, sd] finite with sd >= 0 (got {n:?})"
                )),
                (None, Some(u)) if !finite(&u) || u[1] < u[0] => out.push(format!(
                    "{at}.uniform: [low, high] finite with low <= high (got {u:?})"
                )),
                _ => {}
            }
            let (lo, hi) = (d.min.unwrap_or(f64::MIN), d.max.unwrap_or(f64::MAX));
            if lo.is_nan() || hi.is_nan() || lo > hi {
                out.push(format!("{at}: min must be <= max"));
            }
            if d.count.is_some_and(|n| n == 0 || n > MAX_COUNT) {
                out.push(format!("{at}.count: 1 to {MAX_COUNT}"));
            }
        }
        out
    }

    /// The values run `run` draws: each key with one value, or `count` values.
    pub fn draws(&self, run: usize) -> Vec<(String, Vec<f64>)> {
        self.vary
            .iter()
            .map(|(key, d)| {
                let mut rng = NoiseRng::new(self.stream(run, key));
                let n = d.count.unwrap_or(1);
                (key.clone(), (0..n).map(|_| d.sample(&mut rng)).collect())
            })
            .collect()
    }

    /// The column names of the drawn values: the key, or `key[i]` for an array.
    pub fn columns(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (key, d) in &self.vary {
            match d.count {
                None => out.push(key.clone()),
                Some(n) => out.extend((0..n).map(|i| format!("{key}[{i}]"))),
            }
        }
        out
    }

    /// The sensor-noise seed of run `run` (below 2^63: a TOML integer holds it).
    pub fn run_seed(&self, run: usize) -> u64 {
        self.stream(run, "seed") >> 1
    }

    /// The seed of the draws of `key` in run `run`: independent of the other keys.
    fn stream(&self, run: usize, key: &str) -> u64 {
        // FNV-1a of the key, mixed with the campaign's seed and the run index.
        let mut h: u64 = 0xCBF2_9CE4_8422_2325;
        for b in key.bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01B3);
        }
        let mut s = self.seed ^ h.rotate_left(17) ^ (run as u64).wrapping_mul(0x9E37_79B9);
        splitmix64(&mut s)
    }
}

/// The rig file of one run of a campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRig {
    /// The file's text.
    pub text: String,
    /// The drawn values, per key.
    pub draws: Vec<(String, Vec<f64>)>,
}

/// Why a run's rig file could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("campaign.vary.{key:?}: {why}")]
pub struct DrawError {
    /// The key.
    pub key: String,
    /// What is wrong.
    pub why: String,
}

/// Run `run`'s rig file: `source` (the campaign's rig file as a TOML table; `rig`, the
/// same file loaded) with the run's draws, seed and `domain`, without `[campaign]`, and
/// every path absolute, so the file works from any folder.
pub fn run_rig(
    source: &toml::Table,
    rig: &RigConfig,
    cfg: &CampaignConfig,
    run: usize,
    domain: &str,
) -> Result<RunRig, DrawError> {
    let mut t = source.clone();
    t.remove("campaign");
    absolute_paths(&mut t, rig).map_err(|why| DrawError {
        key: "psd.calibration".into(),
        why,
    })?;
    t.insert(
        "seed".into(),
        toml::Value::Integer(i64::try_from(cfg.run_seed(run)).unwrap_or(i64::MAX)),
    );
    t.insert("domain".into(), toml::Value::String(domain.into()));
    let draws = cfg.draws(run);
    for (key, values) in &draws {
        let value = match cfg.vary[key].count {
            None => toml::Value::Float(values[0]),
            Some(_) => toml::Value::Array(values.iter().map(|&v| toml::Value::Float(v)).collect()),
        };
        set_path(&mut t, key, value).map_err(|why| DrawError {
            key: key.clone(),
            why,
        })?;
    }
    let text = toml::to_string(&t).map_err(|e| DrawError {
        key: String::new(),
        why: format!("the run's rig file cannot be written: {e}"),
    })?;
    Ok(RunRig { text, draws })
}

/// Sets the dotted `key` of `t` to `value`, creating the tables on the way.
fn set_path(t: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let mut segments: Vec<&str> = key.split('.').collect();
    let last = segments.pop().unwrap_or_default();
    let mut cur = t;
    let mut at = String::new();
    for s in segments {
        at = if at.is_empty() {
            s.into()
        } else {
            format!("{at}.{s}")
        };
        let next = cur
            .entry(s)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match next {
            toml::Value::Table(inner) => inner,
            _ => return Err(format!("{at} is a value in the rig file, not a section")),
        };
    }
    if let Some(toml::Value::Table(_)) = cur.get(last) {
        return Err(format!("{key} is a section of the rig file, not a value"));
    }
    cur.insert(last.into(), value);
    Ok(())
}

/// Makes every path of the rig file absolute, as `rig` (the file loaded) resolved it: the
/// scenario, the iceoryx2 config, the PSD calibration and the commands of `[[process]]`
/// given as paths (a campaign runs on the plant: no replay log).
fn absolute_paths(t: &mut toml::Table, rig: &RigConfig) -> Result<(), String> {
    let text = |p: &Path| toml::Value::String(p.display().to_string());
    t.insert(
        "scenario".into(),
        text(&absolute(&rig.resolve(&rig.scenario))),
    );
    // Already resolved by `RigConfig::from_file` (the file named, or the one beside it).
    if let Some(p) = &rig.iceoryx2 {
        t.insert("iceoryx2".into(), text(&absolute(p)));
    }
    let calibration = text(&absolute(&rig.resolve(&rig.psd.calibration)));
    set_path(t, "psd.calibration", calibration)?;
    if let Some(toml::Value::Array(list)) = t.get_mut("process") {
        for entry in list.iter_mut() {
            let Some(toml::Value::String(c)) = entry.get_mut("command") else {
                continue;
            };
            if c.contains('/') && !Path::new(c.as_str()).is_absolute() {
                *c = absolute(&rig.resolve(Path::new(c.as_str())))
                    .display()
                    .to_string();
            }
        }
    }
    Ok(())
}

/// `p` against the working folder when it is relative.
fn absolute(p: &Path) -> std::path::PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(text: &str) -> CampaignConfig {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn draws_follow_their_distribution_and_repeat() {
        let c = cfg(r#"
            seed = 5
            [vary]
            "plant.drag" = { uniform = [0.001, 0.003] }
            "plant.deviation.thrust_scale" = { normal = [1.0, 0.1], count = 8, max = 1.05 }
        "#);
        assert!(c.validate().is_empty(), "{:?}", c.validate());
        let runs: Vec<_> = (0..2000).map(|i| c.draws(i)).collect();
        assert_eq!(runs[7], c.draws(7), "the same run draws the same values");
        // In the keys' order: "plant.deviation..." before "plant.drag".
        assert_eq!(runs[0][1].0, "plant.drag");
        let drag: Vec<f64> = runs.iter().map(|d| d[1].1[0]).collect();
        assert!(drag.iter().all(|v| (0.001..0.003).contains(v)));
        let mean = drag.iter().sum::<f64>() / drag.len() as f64;
        assert!((mean - 0.002).abs() < 3e-5, "uniform mean {mean}");
        let thrust: Vec<f64> = runs.iter().flat_map(|d| d[0].1.clone()).collect();
        assert_eq!(thrust.len(), 2000 * 8);
        assert!(thrust.iter().all(|&v| v <= 1.05));
        // The normal clipped at mean + 0.5 sd: P(v < 1.05) = Phi(0.5) = 0.6915.
        let below = thrust.iter().filter(|&&v| v < 1.05).count() as f64 / thrust.len() as f64;
        assert!((below - 0.6915).abs() < 0.012, "{below}");
        let under = thrust.iter().filter(|&&v| v < 0.9).count() as f64 / thrust.len() as f64;
        assert!((under - 0.1587).abs() < 0.01, "P(v < mean - sd) = {under}");
    }

    #[test]
    fn a_key_draws_the_same_whatever_the_other_keys() {
        let one = cfg("[vary]\n\"plant.drag\" = { uniform = [0.0, 1.0] }\n");
        let two = cfg(
            "[vary]\n\"plant.drag\" = { uniform = [0.0, 1.0] }\n\"plant.a\" = { uniform = [0.0, 1.0] }\n",
        );
        for i in 0..20 {
            let d2 = two.draws(i);
            let drag = d2.iter().find(|(k, _)| k == "plant.drag").unwrap();
            assert_eq!(one.draws(i)[0], *drag);
        }
        assert_ne!(one.draws(0)[0].1, one.draws(1)[0].1);
    }

    #[test]
    fn bad_sections_are_refused_naming_the_key() {
        let c = cfg(r#"
            max_wall_s = -1
            [vary]
            "plant.drag" = { normal = [0.0, -1.0] }
            "plant..x" = { uniform = [0.0, 1.0] }
            "seed" = { uniform = [0.0, 1.0] }
            "plant.tilt_deg" = { uniform = [1.0, 0.0], count = 0 }
            "plant.latch_tolerance" = { normal = [0.0, 1.0], uniform = [0.0, 1.0] }
            "plant.servo.kp" = { uniform = [1.0, 2.0], min = 3.0, max = 2.0 }
        "#);
        let p = c.validate();
        for want in [
            "campaign.max_wall_s",
            "\"plant.drag\".normal",
            "\"plant..x\": a dotted path",
            "\"seed\": the campaign sets",
            "\"plant.tilt_deg\".uniform",
            "\"plant.tilt_deg\".count",
            "\"plant.latch_tolerance\": give exactly one",
            "\"plant.servo.kp\": min must be",
        ] {
            assert!(p.iter().any(|m| m.contains(want)), "{want} not in {p:#?}");
        }
        assert_eq!(p.len(), 8, "{p:#?}");
    }

    #[test]
    fn set_path_creates_sections_and_refuses_to_replace_one() {
        let mut t: toml::Table = toml::from_str("a = 1\n[plant]\ndrag = 0.0\n").unwrap();
        set_path(&mut t, "plant.deviation.mass_scale.robot", 1.5.into()).unwrap();
        set_path(&mut t, "plant.drag", 0.25.into()).unwrap();
        assert_eq!(
            t["plant"]["deviation"]["mass_scale"]["robot"].as_float(),
            Some(1.5)
        );
        assert_eq!(t["plant"]["drag"].as_float(), Some(0.25));
        assert!(set_path(&mut t, "a.b", 1.0.into())
            .unwrap_err()
            .contains("a is a value"));
        assert!(set_path(&mut t, "plant", 1.0.into())
            .unwrap_err()
            .contains("a section"));
    }
}
