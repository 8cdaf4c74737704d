//! A campaign's `report/summary.json` as `mulligan campaign compare` reads it: the keys it needs
//! present, every success rate a number in [0, 1] (or null: an arm not evaluated) and every
//! discordant count a non-negative integer; and [`first_difference`], which names where two
//! campaigns' configurations differ.

use serde_json::Value;

use crate::FieldError;

/// The top-level keys `compare` reads.
pub const REQUIRED: [&str; 6] = ["task", "rounds", "budget", "evaluation", "seed", "results"];

/// `text` as a summary: JSON, with the [`REQUIRED`] keys and results that [`check`] accepts.
pub fn parse(text: &str) -> Result<Value, FieldError> {
    let summary: Value =
        serde_json::from_str(text).map_err(|e| FieldError::new("summary", format!("not JSON: {e}")))?;
    check(&summary)?;
    Ok(summary)
}

/// Checks what `compare` reads of a summary.
pub fn check(summary: &Value) -> Result<(), FieldError> {
    if !summary.is_object() {
        return Err(FieldError::new("summary", "is not an object"));
    }
    for key in REQUIRED {
        if summary.get(key).is_none() {
            return Err(FieldError::new(key, "is missing"));
        }
    }
    let arms = summary["results"]["arms"].as_object().ok_or(FieldError::new("results.arms", "is not an object"))?;
    for (arm, rows) in arms {
        let rows = rows.as_array().ok_or(FieldError::new(format!("results.arms.{arm}"), "is not a list"))?;
        for (i, r) in rows.iter().enumerate() {
            let field = format!("results.arms.{arm}[{i}]");
            if r["round"].as_u64().is_none() {
                return Err(FieldError::new(format!("{field}.round"), format!("{} is not a round number", r["round"])));
            }
            let rate = &r["evaluation"]["rate"];
            if !rate.is_null() && !rate.as_f64().is_some_and(|v| (0.0..=1.0).contains(&v)) {
                return Err(FieldError::new(
                    format!("{field}.evaluation.rate"),
                    format!("{rate} is not a rate in [0, 1]"),
                ));
            }
        }
    }
    for (i, p) in summary["results"]["paired_mcnemar"].as_array().into_iter().flatten().enumerate() {
        for key in ["a_only", "b_only"] {
            if !p[key].is_null() && p[key].as_u64().is_none() {
                return Err(FieldError::new(
                    format!("results.paired_mcnemar[{i}].{key}"),
                    format!("{} is not a count", p[key]),
                ));
            }
        }
    }
    Ok(())
}

/// The first key (in key order) at which two configurations differ (`train.actor_steps`), if any;
/// `at` is the path of `a` and `b` themselves (`""` at the top).
pub fn first_difference(a: &Value, b: &Value, at: &str) -> Option<String> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            keys.into_iter().find_map(|k| {
                let path = if at.is_empty() { k.clone() } else { format!("{at}.{k}") };
                first_difference(x.get(k).unwrap_or(&Value::Null), y.get(k).unwrap_or(&Value::Null), &path)
            })
        }
        _ if a == b => None,
        _ => Some(at.to_owned()),
    }
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    fn summary() -> Value {
        json!({
            "task": "square", "rounds": 2, "budget": 10, "evaluation": 8, "seed": 3,
            "results": {
                "arms": { "A": [ { "round": 0, "evaluation": { "rate": 0.5 } }, { "round": 1, "evaluation": { "rate": null } } ] },
                "paired_mcnemar": [ { "a_only": 2, "b_only": 0 } ]
            }
        })
    }

    #[test]
    fn a_whole_summary_is_accepted() {
        assert_eq!(parse(&summary().to_string()).unwrap(), summary());
    }

    #[test]
    fn errors_name_the_field() {
        let field = |edit: fn(&mut Value)| {
            let mut s = summary();
            edit(&mut s);
            parse(&s.to_string()).unwrap_err().field
        };
        assert_eq!(
            field(|s| s["results"]["arms"]["A"][1]["evaluation"]["rate"] = json!(7.5)),
            "results.arms.A[1].evaluation.rate"
        );
        assert_eq!(
            field(|s| s["results"]["arms"]["A"][0]["evaluation"]["rate"] = json!(-3)),
            "results.arms.A[0].evaluation.rate"
        );
        assert_eq!(field(|s| s["results"]["arms"]["A"][0]["round"] = json!(-1)), "results.arms.A[0].round");
        assert_eq!(
            field(|s| s["results"]["paired_mcnemar"][0]["b_only"] = json!(-2)),
            "results.paired_mcnemar[0].b_only"
        );
        assert_eq!(field(|s| s["results"]["arms"]["A"] = json!({})), "results.arms.A");
        assert_eq!(field(|s| s["results"] = json!([])), "results.arms");
        assert_eq!(field(|s| _ = s.as_object_mut().unwrap().remove("seed")), "seed");
        assert_eq!(field(|s| *s = json!([1, 2])), "summary");
        assert_eq!(parse("{").unwrap_err().field, "summary");
    }

    #[test]
    fn the_first_difference_is_named_by_its_dotted_key() {
        let a = json!({ "train": { "actor_steps": 10, "lr": 1e-3 }, "rounds": 2 });
        let mut b = a.clone();
        assert_eq!(first_difference(&a, &b, ""), None);
        b["train"]["actor_steps"] = json!(12);
        assert_eq!(first_difference(&a, &b, "").as_deref(), Some("train.actor_steps"));
        b["extra"] = json!(true);
        assert_eq!(first_difference(&a, &b, "").as_deref(), Some("extra"), "a key only one side has");
    }
}
