//! Merges the `ensemble.json` reports of `radarmap eval --ensemble N` runs made over disjoint sets of worlds
//! (two halves run in parallel on a 2-core machine) into one: `ensemble_merge OUT_DIR A.json B.json ...`
//! writes `OUT_DIR/ensemble.{json,md,png}` as one run over all the worlds would (same family, same members:
//! the first report's members are kept and every other report must have the same ones).
use radarmap::eval::{EvalReport, ensemble_markdown, write_ensemble_chart, write_json_and_markdown};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((out, inputs)) = args.split_first() else {
        return Err("usage: ensemble_merge OUT_DIR A.json B.json ...".into());
    };
    let mut merged: Option<EvalReport> = None;
    for path in inputs {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
        let r: EvalReport = serde_json::from_str(&text).map_err(|e| format!("{path}: {e}"))?;
        match &mut merged {
            None => merged = Some(r),
            Some(m) => {
                let same = serde_json::to_value(&m.members)? == serde_json::to_value(&r.members)?;
                if !same {
                    return Err(format!("{path}: other sensor models than {}", inputs[0]).into());
                }
                if m.calibrated_on != r.calibrated_on || m.from_true_pose != r.from_true_pose {
                    return Err(format!(
                        "{path}: another calibration start or pose source than {}",
                        inputs[0]
                    )
                    .into());
                }
                m.rows.extend(r.rows);
                m.pictures.extend(r.pictures);
                m.ensemble.extend(r.ensemble);
            }
        }
    }
    let report = merged.ok_or("no report given")?;
    let out = std::path::Path::new(out);
    std::fs::create_dir_all(out)?;
    write_json_and_markdown(out, "ensemble", &report, &ensemble_markdown(&report))?;
    write_ensemble_chart(&report, &out.join("ensemble.png"))?;
    println!(
        "{} worlds x presets x cells -> {}",
        report.ensemble.len(),
        out.display()
    );
    Ok(())
}
