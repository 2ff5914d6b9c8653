//! Observed data: values, the channel of each, and how they were made (β per group, noise level).
//!
//! JSON holds everything. CSV holds `channel,value` rows after one comment line
//! `# pisces-meta: {json}` carrying the metadata.

use crate::{Error, OutputLayout};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// How a data set was made; all fields optional for data from elsewhere.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetMeta {
    /// Scale β_c of each noise group (mean absolute noise-free output), used by relative noise.
    #[serde(default)]
    pub beta: BTreeMap<String, f64>,
    /// The relative noise level γ used to make synthetic data.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_level: Option<f64>,
    /// The seed of the synthetic noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Parameter values the data were made at.
    #[serde(default)]
    pub nominal: BTreeMap<String, f64>,
    /// Free text: where the data come from.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
}

/// Observed values with the channel of each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dataset {
    pub values: Vec<f64>,
    pub channels: Vec<String>,
    #[serde(default)]
    pub meta: DatasetMeta,
}

impl Dataset {
    /// A data set; rejects unequal lengths and non-finite values.
    pub fn new(values: Vec<f64>, channels: Vec<String>, meta: DatasetMeta) -> Result<Self, String> {
        let d = Dataset { values, channels, meta };
        d.validate()?;
        Ok(d)
    }

    fn validate(&self) -> Result<(), String> {
        if self.values.len() != self.channels.len() {
            return Err(format!("{} values but {} channels", self.values.len(), self.channels.len()));
        }
        if self.values.is_empty() {
            return Err("no values".into());
        }
        if let Some(i) = self.values.iter().position(|v| !v.is_finite()) {
            return Err(format!("value {} (channel `{}`) is {}", i + 1, self.channels[i], self.values[i]));
        }
        for (g, b) in &self.meta.beta {
            if !(b.is_finite() && *b > 0.0) {
                return Err(format!("meta.beta.{g} = {b} must be finite and > 0"));
            }
        }
        Ok(())
    }

    /// Number of observations.
    pub fn len(&self) -> usize {
        self.values.len()
    }
    /// True when there are no observations.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Read JSON or CSV (by extension: `.csv` is CSV, anything else JSON).
    pub fn read(path: &Path) -> Result<Self, Error> {
        let text = crate::config::read_input_string(path).map_err(|source| Error::Io { path: path.into(), source })?;
        Self::parse(&text, path)
    }

    /// Parse the text of the data file `path` (JSON or CSV by its extension).
    pub fn parse(text: &str, path: &Path) -> Result<Self, Error> {
        // A byte-order mark, as some editors write, is not part of the data.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let is_csv = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
        let d = if is_csv {
            Self::from_csv(text).map_err(|r| Error::data(path, r))?
        } else {
            // serde_json rejects NaN literals, so a NaN shows up as a parse error naming the line.
            serde_json::from_str::<Dataset>(text).map_err(|e| Error::data(path, e.to_string()))?
        };
        d.validate().map_err(|r| Error::data(path, r))?;
        Ok(d)
    }

    /// The text of the data set as `path` names it: CSV for `.csv`, JSON otherwise.
    pub fn text_for(&self, path: &Path) -> String {
        let is_csv = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
        if is_csv { self.to_csv() } else { serde_json::to_string_pretty(self).expect("dataset serialises") + "\n" }
    }

    /// Write JSON or CSV (by extension), replacing `path` atomically.
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        crate::file::write_atomic(path, self.text_for(path).as_bytes())
            .map_err(|source| Error::Io { path: path.into(), source })
    }

    /// CSV text: metadata comment line, header, `channel,value` rows.
    pub fn to_csv(&self) -> String {
        // The csv crate quotes channel names holding commas, quotes or line breaks.
        let rows = || -> Result<Vec<u8>, Box<dyn std::error::Error>> {
            let mut w = csv::Writer::from_writer(Vec::new());
            w.write_record(["channel", "value"])?;
            for (c, v) in self.channels.iter().zip(&self.values) {
                w.write_record([c.as_str(), &format!("{v:e}")])?;
            }
            Ok(w.into_inner()?)
        };
        let body = rows().expect("writing CSV into memory cannot fail");
        format!(
            "# pisces-meta: {}\n{}",
            serde_json::to_string(&self.meta).expect("meta serialises"),
            String::from_utf8_lossy(&body)
        )
    }

    fn from_csv(text: &str) -> Result<Self, String> {
        let mut meta = DatasetMeta::default();
        let mut body = String::new();
        for line in text.lines() {
            if let Some(rest) = line.strip_prefix('#') {
                if let Some(json) = rest.trim().strip_prefix("pisces-meta:") {
                    meta = serde_json::from_str(json.trim()).map_err(|e| format!("metadata line: {e}"))?;
                }
            } else {
                body.push_str(line);
                body.push('\n');
            }
        }
        let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(body.as_bytes());
        let headers = rdr.headers().map_err(|e| e.to_string())?.clone();
        // Two `value` columns were read silently as the first one.
        for name in ["channel", "value"] {
            if headers.iter().filter(|h| *h == name).count() > 1 {
                return Err(format!("the column `{name}` appears more than once in the header"));
            }
        }
        let ci = headers.iter().position(|h| h == "channel").ok_or("CSV needs a `channel` column")?;
        let vi = headers.iter().position(|h| h == "value").ok_or("CSV needs a `value` column")?;
        let (mut values, mut channels) = (Vec::new(), Vec::new());
        for (row, rec) in rdr.records().enumerate() {
            let rec = rec.map_err(|e| format!("row {}: {e}", row + 1))?;
            let v: f64 = rec
                .get(vi)
                .unwrap_or("")
                .parse()
                .map_err(|e| format!("row {}: value `{}`: {e}", row + 1, rec.get(vi).unwrap_or("")))?;
            values.push(v);
            channels.push(rec.get(ci).unwrap_or("").to_string());
        }
        Ok(Dataset { values, channels, meta })
    }

    /// Check that the data fit a model's outputs: same length, same channel at every position.
    pub fn check_layout(&self, layout: &OutputLayout, file: &Path) -> Result<(), Error> {
        if self.len() != layout.len() {
            return Err(Error::data(
                file,
                format!(
                    "{} values, but the model produces {} outputs (channels {})",
                    self.len(),
                    layout.len(),
                    layout.distinct().join(", ")
                ),
            ));
        }
        if let Some(i) = (0..self.len()).find(|&i| self.channels[i] != layout.channels[i]) {
            return Err(Error::data(
                file,
                format!(
                    "value {} has channel `{}`, but the model's output {} is `{}`",
                    i + 1,
                    self.channels[i],
                    i + 1,
                    layout.channels[i]
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Dataset {
        let mut meta = DatasetMeta::default();
        meta.beta.insert("all".into(), 0.25);
        meta.noise_level = Some(0.1);
        Dataset::new(vec![1.5, -2.0e-3, 3.25], vec!["vx".into(), "vy".into(), "vx".into()], meta).unwrap()
    }

    #[test]
    fn csv_and_json_round_trip() {
        let dir = std::env::temp_dir().join(format!("pisces-ds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let d = sample();
        for name in ["d.csv", "d.json"] {
            let p = dir.join(name);
            d.write(&p).unwrap();
            assert_eq!(Dataset::read(&p).unwrap(), d, "{name}");
        }
    }

    #[test]
    fn awkward_channel_names_and_a_bom_round_trip() {
        let dir = std::env::temp_dir().join(format!("pisces-ds-bom-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let d = Dataset::new(vec![1.0, 2.0], vec!["v,x".into(), "say \"hi\"".into()], DatasetMeta::default()).unwrap();
        let p = dir.join("d.csv");
        d.write(&p).unwrap();
        assert_eq!(Dataset::read(&p).unwrap(), d);
        let p = dir.join("bom.json");
        std::fs::write(&p, format!("\u{feff}{}", serde_json::to_string(&d).unwrap())).unwrap();
        assert_eq!(Dataset::read(&p).unwrap(), d);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A repeated `value` or `channel` column is refused, not read as its first copy.
    #[test]
    fn duplicate_columns_are_refused() {
        for text in ["channel,value,value\nvx,1,2\n", "channel,value,channel\nvx,1,vy\n"] {
            let e = Dataset::parse(text, Path::new("d.csv")).unwrap_err().to_string();
            assert!(e.contains("d.csv") && e.contains("appears more than once"), "{e}");
        }
        let ok = Dataset::parse("channel,value,note,note\nvx,1,a,b\n", Path::new("d.csv")).unwrap();
        assert_eq!(ok.values, vec![1.0]);
    }

    #[test]
    fn bad_data_is_named() {
        let e = Dataset::from_csv("channel,value\nvx,1\nvy,NaN\n").map(|d| d.validate());
        assert!(matches!(e, Ok(Err(ref m)) if m.contains("value 2")), "{e:?}");
        let d = sample();
        let layout = OutputLayout { channels: vec!["vx".into(), "vx".into(), "vx".into()] };
        let e = d.check_layout(&layout, Path::new("x.json")).unwrap_err().to_string();
        assert!(e.contains("x.json") && e.contains("value 2") && e.contains("`vy`"), "{e}");
    }
}
