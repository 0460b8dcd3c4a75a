//! The keys a case may hold, so that no field is silently ignored: an
//! unknown key gets a warning naming its path and the closest known key,
//! and a key of a contract version not implemented yet is refused.

use serde_json::{Map, Value};

use crate::error::{Result, invalid};

/// What may stand under a key.
enum Node {
    /// A value whose inside is not checked here (numbers, strings, lists
    /// of numbers; their types are the deserialiser's).
    Value,
    /// An object with these keys.
    Object(&'static [(&'static str, Node)]),
    /// An object with these keys, where an unknown one is an error: a
    /// misspelt `angles.unit` would change every angle of the case.
    Strict(&'static [(&'static str, Node)]),
    /// A list of objects with these keys (`null` entries allowed).
    List(&'static [(&'static str, Node)]),
}

const TARGET: &[(&str, Node)] = &[
    ("id", Node::Value),
    ("azimuth", Node::Value),
    ("elevation", Node::Value),
    ("altitude", Node::Value),
    ("altitude_std", Node::Value),
    ("azimuth_std", Node::Value),
    ("elevation_std", Node::Value),
    ("bistatic_range", Node::Value),
    ("tdoa", Node::Value),
    ("bistatic_range_std", Node::Value),
    ("tdoa_std", Node::Value),
    ("track", Node::Value),
    ("time", Node::Value),
    ("known_position", Node::Value),
    ("known_position_std", Node::Value),
];

const NOISE: &[(&str, Node)] = &[
    ("azimuth_std", Node::Value),
    ("elevation_std", Node::Value),
    ("bistatic_range_std", Node::Value),
    ("tdoa_std", Node::Value),
];

const BIAS_MODEL: &[(&str, Node)] = &[
    ("azimuth", Node::Value),
    ("elevation", Node::Value),
    ("range", Node::Value),
];

const FRAME: &[(&str, Node)] = &[("type", Node::Value), ("origin", Node::Value)];

const ANGLES: &[(&str, Node)] = &[("unit", Node::Value), ("azimuth", Node::Value)];

const CASE: &[(&str, Node)] = &[
    ("receiver", Node::Value),
    ("transmitters", Node::Value),
    ("targets", Node::List(TARGET)),
    ("noise", Node::Object(NOISE)),
    ("bias_model", Node::Object(BIAS_MODEL)),
    ("speed_of_light", Node::Value),
    ("frame", Node::Strict(FRAME)),
    ("angles", Node::Strict(ANGLES)),
    // Written by `simulate --truth` and read by `crlb`; `locate` ignores it.
    ("truth", Node::Value),
];

/// Keys of contract version 3 (receiver networks, Doppler, velocity), by
/// the object they belong in: refused rather than ignored, since a case
/// read without them would be solved as a different case.
const VERSION_3: &[(&str, &[&str])] = &[
    ("", &["receivers"]),
    (
        "targets[]",
        &[
            "by_receiver",
            "range_rate",
            "doppler",
            "range_rate_std",
            "doppler_std",
            "known_velocity",
            "known_velocity_std",
        ],
    ),
    ("", &["carrier_frequency"]),
    ("noise", &["range_rate_std", "doppler_std"]),
    ("bias_model", &["range_rate"]),
];

/// Checks every key of `case` (a JSON object) against the contract: the
/// warnings for unknown keys, in key order, and `case` with them
/// removed.
///
/// # Errors
/// A key of contract version 3, which is not implemented yet.
pub(crate) fn check_keys(case: &mut Value) -> Result<Vec<String>> {
    let mut warnings = Vec::new();
    if let Value::Object(map) = case {
        object(map, CASE, "", "", false, &mut warnings)?;
    }
    Ok(warnings)
}

/// `path` is the key's printed path (`targets[2]`), `kind` the same with
/// indices dropped (`targets[]`), for [`VERSION_3`].
fn object(
    map: &mut Map<String, Value>,
    known: &'static [(&'static str, Node)],
    path: &str,
    kind: &str,
    strict: bool,
    warnings: &mut Vec<String>,
) -> Result<()> {
    let mut unknown = Vec::new();
    for (key, value) in map.iter_mut() {
        let full = if path.is_empty() {
            key.clone()
        } else {
            format!("{path}.{key}")
        };
        match known.iter().find(|(k, _)| k == key) {
            Some((_, Node::Value)) => {}
            Some((_, node @ (Node::Object(keys) | Node::Strict(keys)))) => {
                if let Value::Object(inner) = value {
                    let strict = matches!(node, Node::Strict(_));
                    object(inner, keys, &full, &join(kind, key), strict, warnings)?;
                }
            }
            Some((_, Node::List(keys))) => {
                if let Value::Array(items) = value {
                    for (i, item) in items.iter_mut().enumerate() {
                        if let Value::Object(inner) = item {
                            object(
                                inner,
                                keys,
                                &format!("{full}[{i}]"),
                                &format!("{}[]", join(kind, key)),
                                false,
                                warnings,
                            )?;
                        }
                    }
                }
            }
            None => {
                if VERSION_3
                    .iter()
                    .any(|(at, keys)| *at == kind && keys.contains(&key.as_str()))
                {
                    return Err(invalid(
                        full,
                        "a field of contract version 3 (receiver networks, Doppler, velocity), which this \
                         version does not implement yet",
                    ));
                }
                let why = match closest(key, known) {
                    Some(k) => format!("unknown field; did you mean \"{k}\"?"),
                    None => format!(
                        "unknown field (known here: {})",
                        known.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(", ")
                    ),
                };
                if strict {
                    return Err(invalid(full, why));
                }
                warnings.push(format!("{full}: {why}"));
                unknown.push(key.clone());
            }
        }
    }
    for key in unknown {
        map.remove(&key);
    }
    Ok(())
}

fn join(kind: &str, key: &str) -> String {
    if kind.is_empty() {
        key.to_string()
    } else {
        format!("{kind}.{key}")
    }
}

/// The known key nearest to `key` in edit distance, if it is near enough
/// to be a slip (at most a third of the key's letters, and at least 2).
fn closest(key: &str, known: &'static [(&'static str, Node)]) -> Option<&'static str> {
    let key = key.to_ascii_lowercase();
    let limit = (key.chars().count() / 3).max(2);
    known
        .iter()
        .map(|(k, _)| (edit_distance(&key, k), *k))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k)
}

/// Optimal-string-alignment distance: insertions, deletions, substitutions
/// and swaps of neighbours (`angels` is one swap from `angles`).
fn edit_distance(a: &str, b: &str) -> usize {
    let (a, b): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
    let w = b.len() + 1;
    let mut d = vec![0usize; (a.len() + 1) * w];
    for i in 0..=a.len() {
        d[i * w] = i;
    }
    for (j, cell) in d.iter_mut().enumerate().take(w) {
        *cell = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut best = (d[(i - 1) * w + j] + 1)
                .min(d[i * w + j - 1] + 1)
                .min(d[(i - 1) * w + j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                best = best.min(d[(i - 2) * w + j - 2] + 1);
            }
            d[i * w + j] = best;
        }
    }
    d[a.len() * w + b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::schema::{
        AnglesJson, AzimuthWord, BiasModelJson, CaseJson, FrameJson, NoiseJson, TargetJson,
    };

    fn warnings_of(text: &str) -> Result<Vec<String>> {
        let mut v: Value = serde_json::from_str(text).expect("test JSON");
        check_keys(&mut v)
    }

    #[test]
    fn a_swap_is_one_edit() {
        assert_eq!(edit_distance("angels", "angles"), 1);
        assert_eq!(edit_distance("azimuth", "azimuth"), 0);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
    }

    #[test]
    fn unknown_keys_are_named_with_their_path_and_nearest_key() {
        let e = warnings_of(r#"{"angles": {"units": "deg"}}"#).expect_err("strict");
        assert_eq!(
            e.to_string(),
            "angles.units: unknown field; did you mean \"unit\"?"
        );
        let w = warnings_of(
            r#"{"angels": {}, "targets": [{}, {"azimth": 1, "colour": "red"}], "noise": {"tdoa_sd": 1}}"#,
        )
        .expect("no version-3 key");
        assert_eq!(
            w,
            [
                "angels: unknown field; did you mean \"angles\"?",
                "noise.tdoa_sd: unknown field; did you mean \"tdoa_std\"?",
                "targets[1].azimth: unknown field; did you mean \"azimuth\"?",
                "targets[1].colour: unknown field (known here: id, azimuth, elevation, altitude, altitude_std, \
                 azimuth_std, elevation_std, bistatic_range, tdoa, bistatic_range_std, tdoa_std, track, time, \
                 known_position, known_position_std)",
            ]
        );
    }

    #[test]
    fn version_3_keys_are_refused_where_they_belong() {
        let e = warnings_of(r#"{"receivers": []}"#)
            .expect_err("a version-3 key")
            .to_string();
        assert!(e.starts_with("receivers:") && e.contains("version 3"), "{e}");
        let e = warnings_of(r#"{"targets": [{"range_rate": [1]}]}"#)
            .expect_err("a version-3 key")
            .to_string();
        assert!(e.starts_with("targets[0].range_rate:"), "{e}");
        // Out of place it is an ordinary unknown key.
        let w = warnings_of(r#"{"noise": {"receivers": 1}}"#).expect("an ordinary key");
        assert_eq!(w.len(), 1);
    }

    #[test]
    fn a_written_case_has_only_known_keys() {
        // Every field the writer can emit, all present.
        let t = TargetJson {
            id: Some("a".into()),
            azimuth: Some(1.0),
            elevation: Some(0.1),
            altitude: Some(100.0),
            altitude_std: Some(1.0),
            azimuth_std: Some(0.01),
            elevation_std: Some(0.01),
            bistatic_range: Some(vec![Some(1.0)]),
            tdoa: Some(vec![Some(1.0)]),
            bistatic_range_std: Some(vec![Some(1.0)]),
            tdoa_std: Some(vec![Some(1.0)]),
            track: Some("k".into()),
            time: Some(0.0),
            known_position: Some(vec![0.0, 0.0, 0.0]),
            known_position_std: Some(1.0),
        };
        let case = CaseJson {
            receiver: Some(vec![0.0, 0.0, 0.0]),
            transmitters: vec![vec![1.0, 0.0, 0.0]],
            targets: vec![t],
            noise: NoiseJson {
                azimuth_std: Some(1.0),
                elevation_std: Some(1.0),
                bistatic_range_std: Some(1.0),
                tdoa_std: Some(1.0),
            },
            bias_model: BiasModelJson {
                elevation: Some(AzimuthWord::Common),
                ..Default::default()
            },
            speed_of_light: Some(3e8),
            frame: Some(FrameJson::Geodetic {
                origin: Some(vec![0.0, 0.0, 0.0]),
            }),
            angles: Some(AnglesJson::default()),
        };
        let mut v = serde_json::to_value(&case).expect("serialisable");
        assert_eq!(check_keys(&mut v).expect("known keys"), Vec::<String>::new());
    }
}
