//! Every option of `locate` and `simulate` is declared once: the command
//! line and the JSON settings (which the Python keywords are) accept each
//! one, read it the same way, and share one default.

#![cfg(feature = "cli")]

use clap::{ArgAction, Args, Command, FromArgMatches};
use ctls_radar::command::{LocateSettings, SimulateSettings};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Value, json};

fn from_cli<T: Args + FromArgMatches>(args: &[&str]) -> T {
    let cmd = T::augment_args(Command::new("t").no_binary_name(true));
    let matches = cmd
        .try_get_matches_from(args)
        .unwrap_or_else(|e| panic!("{args:?}: {e}"));
    T::from_arg_matches(&matches).expect("matches of its own command")
}

fn from_json<T: DeserializeOwned>(v: Value) -> T {
    serde_json::from_value(v.clone()).unwrap_or_else(|e| panic!("{v}: {e}"))
}

/// Each option's command-line words and JSON value, for every value an
/// option with a list of values takes, and one sample otherwise.
fn samples<T: Args>() -> Vec<(String, Vec<String>, Value)> {
    let cmd = T::augment_args(Command::new("t"));
    let mut out = Vec::new();
    for arg in cmd.get_arguments() {
        let id = arg.get_id().to_string();
        let long = format!("--{}", arg.get_long().expect("every option is a long one"));
        match arg.get_action() {
            ArgAction::SetTrue => out.push((id, vec![long], json!(true))),
            ArgAction::SetFalse => out.push((id, vec![long], json!(false))),
            _ => {
                let values = arg.get_possible_values();
                if values.is_empty() {
                    let (word, value) = if arg.get_value_delimiter().is_some() {
                        ("1,2,3".to_string(), json!([1.0, 2.0, 3.0]))
                    } else {
                        ("3".to_string(), json!(3))
                    };
                    out.push((id, vec![long, word], value));
                } else {
                    for v in values {
                        let w = v.get_name().to_string();
                        out.push((id.clone(), vec![long.clone(), w.clone()], json!(w)));
                    }
                }
            }
        }
    }
    out
}

fn every_surface_agrees<T>()
where
    T: Args + FromArgMatches + DeserializeOwned + Serialize + Default + PartialEq + std::fmt::Debug,
{
    // One default.
    let none: T = from_cli(&[]);
    assert_eq!(none, T::default(), "the command line's defaults");
    assert_eq!(
        from_json::<T>(json!({})),
        T::default(),
        "the JSON settings' defaults"
    );
    // One set of names: the command line's ids are the JSON keys.
    let Value::Object(keys) = serde_json::to_value(T::default()).expect("serialisable") else {
        panic!("settings are an object")
    };
    let mut ids: Vec<String> = T::augment_args(Command::new("t"))
        .get_arguments()
        .map(|a| a.get_id().to_string())
        .collect();
    let mut names: Vec<String> = keys.keys().cloned().collect();
    ids.sort();
    names.sort();
    assert_eq!(ids, names);
    // The defaults written back read as the defaults.
    assert_eq!(from_json::<T>(Value::Object(keys)), T::default());
    // Each value read the same way.
    for (id, words, value) in samples::<T>() {
        let words: Vec<&str> = words.iter().map(String::as_str).collect();
        let cli: T = from_cli(&words);
        let mut settings = serde_json::Map::new();
        settings.insert(id.clone(), value.clone());
        let json: T = from_json(Value::Object(settings));
        assert_eq!(cli, json, "{id}: {words:?} against {value}");
    }
}

#[test]
fn locate_options_are_declared_once() {
    every_surface_agrees::<LocateSettings>();
}

#[test]
fn simulate_options_are_declared_once() {
    every_surface_agrees::<SimulateSettings>();
}

#[test]
fn a_bad_word_is_named_with_the_allowed_ones() {
    let e = serde_json::from_value::<LocateSettings>(json!({"loss": "l1"}))
        .expect_err("refused")
        .to_string();
    assert_eq!(e, "'l1' is not one of linear, huber, cauchy");
    let e = serde_json::from_value::<LocateSettings>(json!({"estimater": "ml"}))
        .expect_err("refused")
        .to_string();
    assert!(e.starts_with("unknown field `estimater`"), "{e}");
}
