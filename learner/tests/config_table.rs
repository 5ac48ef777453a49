//! Every run config under `configs/train/` resolves (base recipe + the file's overrides) to
//! exactly the keys and values recorded in `tests/data/resolved_configs.json`, so moving
//! shared keys into a base file cannot silently change a run. Re-record with
//! `CPGRL_RECORD_CONFIGS=1 cargo test --release -p learner --test config_table` after an
//! intended change.

use learner::runner::TrainConfig;
use serde_json::{Map, Value};
use std::collections::BTreeMap;
use std::path::Path;

fn flatten(prefix: &str, v: &Value, out: &mut BTreeMap<String, Value>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        _ => {
            out.insert(prefix.to_string(), v.clone());
        }
    }
}

fn resolved_table() -> BTreeMap<String, BTreeMap<String, Value>> {
    let dir = actor::resolve_path(Path::new("configs/train"));
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    let mut table = BTreeMap::new();
    for f in files {
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        let cfg = TrainConfig::from_file(&f).unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut flat = BTreeMap::new();
        flatten("", &serde_json::to_value(&cfg).unwrap(), &mut flat);
        table.insert(name, flat);
    }
    table
}

#[test]
fn every_train_config_resolves_to_the_recorded_keys() {
    let recorded = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/resolved_configs.json");
    let now = resolved_table();
    if std::env::var_os("CPGRL_RECORD_CONFIGS").is_some() {
        let v: Map<String, Value> = now
            .iter()
            .map(|(k, t)| (k.clone(), Value::Object(t.clone().into_iter().collect())))
            .collect();
        std::fs::write(&recorded, serde_json::to_string_pretty(&v).unwrap() + "\n").unwrap();
        return;
    }
    let text = std::fs::read_to_string(&recorded).unwrap();
    let want: BTreeMap<String, BTreeMap<String, Value>> = serde_json::from_str(&text).unwrap();
    let names_now: Vec<_> = now.keys().collect();
    let names_want: Vec<_> = want.keys().collect();
    // Base files (no `name` of their own) are not run configs; every recorded run config
    // must still exist and resolve to the same table.
    for name in names_want {
        let got = now.get(name).unwrap_or_else(|| {
            panic!("{name} is recorded but no longer exists (have {names_now:?})")
        });
        let w = &want[name];
        for (k, v) in w {
            assert_eq!(got.get(k), Some(v), "{name}: key {k}");
        }
        for k in got.keys() {
            assert!(
                w.contains_key(k),
                "{name}: new key {k} not in the recorded table"
            );
        }
    }
}
