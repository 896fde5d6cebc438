//! Prediction lines: the one writer of `hoi infer` (both models, CSV or JSON
//! lines) and `hoi robot` (JSON lines with the consensus), so that a column,
//! its order and the `unknown` rule ([`crate::report::answer`]) are the same
//! wherever an answer is printed.

use std::io::Write;

use anyhow::Result;

use crate::report;

/// How `hoi infer` prints its answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Csv,
    Jsonl,
}

/// What a line is about: the columns before the answer. `frame` and `robot`
/// are printed when the writer was made with them.
pub struct Subject<'a> {
    pub sample: &'a str,
    pub frame: u64,
    pub robot: &'a str,
}

impl<'a> Subject<'a> {
    /// The columns of a graph's line.
    pub fn of(g: &'a crate::data::Graph) -> Self {
        Self {
            sample: &g.sample,
            frame: g.frame,
            robot: &g.robot,
        }
    }
}

/// Writes one line per answer in a fixed column order: sample, [frame],
/// [robot], label, one probability per class, [seen_by], then any extra
/// JSON fields (the robot's consensus and timestamps).
pub struct PredictionWriter<'a> {
    format: Format,
    labels: &'a [String],
    /// Below this top probability the answer is `unknown` (`confidence.threshold`).
    threshold: f64,
    frame: bool,
    robot: bool,
    seen_by: bool,
}

impl<'a> PredictionWriter<'a> {
    /// A writer for answers about single graphs, with the data's optional
    /// `frame` / `robot` columns.
    pub fn graphs(
        format: Format,
        labels: &'a [String],
        threshold: f64,
        frame: bool,
        robot: bool,
    ) -> Self {
        Self {
            format,
            labels,
            threshold,
            frame,
            robot,
            seen_by: false,
        }
    }

    /// A writer for answers about a robot's view of a frame (GCN-GRU, robots):
    /// frame, robot and the robots whose views took part.
    pub fn views(format: Format, labels: &'a [String], threshold: f64) -> Self {
        Self {
            format,
            labels,
            threshold,
            frame: true,
            robot: true,
            seen_by: true,
        }
    }

    pub fn header(&self, out: &mut dyn Write) -> Result<()> {
        if self.format == Format::Csv {
            let mut cols = vec!["sample".to_string()];
            if self.frame {
                cols.push("frame".into());
            }
            if self.robot {
                cols.push("robot".into());
            }
            cols.push("label".into());
            cols.extend(self.labels.iter().map(|l| format!("p_{l}")));
            if self.seen_by {
                cols.push("seen_by".into());
            }
            csv_line(out, &cols)?;
        }
        Ok(())
    }

    /// One answer; `extra` fields follow in JSON lines and are not part of
    /// the CSV format.
    pub fn line(
        &self,
        out: &mut dyn Write,
        subject: &Subject<'_>,
        p: &[f32],
        seen_by: &[String],
        extra: Vec<(&str, serde_json::Value)>,
    ) -> Result<()> {
        let label = report::answer(self.labels, p, self.threshold);
        match self.format {
            Format::Csv => {
                let mut cols = vec![subject.sample.to_string()];
                if self.frame {
                    cols.push(subject.frame.to_string());
                }
                if self.robot {
                    cols.push(subject.robot.to_string());
                }
                cols.push(label.to_string());
                cols.extend(p.iter().map(|v| format!("{v:.6}")));
                if self.seen_by {
                    cols.push(seen_by.join(";"));
                }
                csv_line(out, &cols)
            }
            Format::Jsonl => {
                let mut fields = vec![("sample", subject.sample.into())];
                if self.frame {
                    fields.push(("frame", subject.frame.into()));
                }
                if self.robot {
                    fields.push(("robot", subject.robot.into()));
                }
                fields.push(("label", label.into()));
                fields.push(("probabilities", self.probabilities(p)));
                if self.seen_by {
                    fields.push(("seen_by", seen_by.into()));
                }
                fields.extend(extra);
                writeln!(out, "{}", json_line(&fields))?;
                Ok(())
            }
        }
    }

    /// `{"label": …, "probabilities": {…}}` of `p`, by the same rule (the
    /// robot's consensus).
    pub fn answer_object(&self, p: &[f32]) -> serde_json::Value {
        serde_json::json!({
            "label": report::answer(self.labels, p, self.threshold),
            "probabilities": self.probabilities(p),
        })
    }

    /// `{label: probability}` (keys sorted, as serde_json's map keeps them).
    fn probabilities(&self, p: &[f32]) -> serde_json::Value {
        self.labels
            .iter()
            .zip(p)
            .map(|(l, v)| (l.clone(), serde_json::Value::from(f64::from(*v))))
            .collect::<serde_json::Map<_, _>>()
            .into()
    }
}

/// One JSON object with its keys in the documented order (`sample` first, as
/// in the CSV), which serde_json's sorted map would not keep.
fn json_line(fields: &[(&str, serde_json::Value)]) -> String {
    let body: Vec<String> = fields
        .iter()
        .map(|(k, v)| format!("{}:{v}", serde_json::Value::from(*k)))
        .collect();
    format!("{{{}}}", body.join(","))
}

fn csv_line(out: &mut dyn Write, cols: &[String]) -> Result<()> {
    let mut w = csv::WriterBuilder::new().from_writer(Vec::new());
    w.write_record(cols)?;
    out.write_all(&w.into_inner()?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels() -> Vec<String> {
        vec!["eat".into(), "read".into()]
    }

    #[test]
    fn columns_follow_the_documented_order_in_both_formats() {
        let labels = labels();
        let subject = Subject {
            sample: "s1",
            frame: 7,
            robot: "r0",
        };
        let seen = vec!["r0".to_string(), "r2".to_string()];
        let mut csv = Vec::new();
        let w = PredictionWriter::views(Format::Csv, &labels, 0.9);
        w.header(&mut csv).unwrap();
        w.line(&mut csv, &subject, &[0.8, 0.2], &seen, vec![])
            .unwrap();
        assert_eq!(
            String::from_utf8(csv).unwrap(),
            "sample,frame,robot,label,p_eat,p_read,seen_by\ns1,7,r0,unknown,0.800000,0.200000,r0;r2\n"
        );
        let mut jsonl = Vec::new();
        let w = PredictionWriter::graphs(Format::Jsonl, &labels, 0.0, false, false);
        w.line(
            &mut jsonl,
            &subject,
            &[0.25, 0.75],
            &[],
            vec![("x", 1.into())],
        )
        .unwrap();
        assert_eq!(
            String::from_utf8(jsonl).unwrap(),
            "{\"sample\":\"s1\",\"label\":\"read\",\"probabilities\":{\"eat\":0.25,\"read\":0.75},\"x\":1}\n"
        );
    }
}
