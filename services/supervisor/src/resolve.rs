//! Resolving what the user typed into one validated pipeline: name or path → file → `--set`,
//! `--duration`, `--lockstep/--realtime` applied → schema-checked [`Pipeline`].

use rt_common::config::{from_value, Mode};
use rt_pipeline::{apply_set, Pipeline};
use std::path::{Path, PathBuf};

/// The resolved pipeline and where it came from.
pub struct Resolved {
    /// Source file.
    pub path: PathBuf,
    /// The parsed pipeline.
    pub pipeline: Pipeline,
    /// The resolved TOML text (what every service reads).
    pub text: String,
    /// The top layer's effective settings (`[task]` merged with its VLM file), for pipelines with `[task]`.
    pub top: Option<rt_top_config::TopConfig>,
}

/// Finds a pipeline file: a path to a `.toml`, or a name in `config/pipelines/`.
pub fn pipeline_path(root: &Path, name_or_path: &str) -> Result<PathBuf, String> {
    let p = Path::new(name_or_path);
    if name_or_path.ends_with(".toml") || p.components().count() > 1 {
        if p.exists() {
            return Ok(p.to_path_buf());
        }
        return Err(format!("pipeline file {} not found", p.display()));
    }
    let f = root.join("config/pipelines").join(format!("{name_or_path}.toml"));
    if f.exists() {
        return Ok(f);
    }
    let mut known: Vec<String> = std::fs::read_dir(root.join("config/pipelines"))
        .map(|rd| rd.filter_map(|e| e.ok()).filter_map(|e| e.path().file_stem().map(|s| s.to_string_lossy().into_owned())).collect())
        .unwrap_or_default();
    known.sort();
    Err(format!("unknown pipeline '{name_or_path}' (known: {})", known.join(", ")))
}

/// Loads and resolves.
pub fn resolve(root: &Path, name_or_path: &str, sets: &[String], duration: Option<f64>, mode: Option<Mode>) -> Result<Resolved, String> {
    let path = pipeline_path(root, name_or_path)?;
    let text = std::fs::read_to_string(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let mut value: toml::Value = toml::from_str(&text).map_err(|e| format!("{}: TOML syntax error: {e}", path.display()))?;
    for s in sets {
        apply_set(&mut value, s)?;
    }
    if let Some(d) = duration {
        apply_set(&mut value, &format!("duration_s={d:?}"))?;
    }
    if let Some(m) = mode {
        apply_set(&mut value, &format!("mode=\"{}\"", m.as_str()))?;
    }
    resolve_skills_backend(&mut value, root, sets)?;
    let label = if sets.is_empty() { path.display().to_string() } else { format!("{} (with --set {})", path.display(), sets.join(" ")) };
    let mut pipeline: Pipeline = from_value(Path::new(&label), value.clone()).map_err(|e| e.to_string())?;
    pipeline.validate(Path::new(&label)).map_err(|e| e.to_string())?;
    // The top layer's one merge: [task] over its VLM file. The resolved pipeline shows the effective values.
    let top = crate::top::resolve(&pipeline, root)?;
    if let Some(t) = &top {
        pipeline.task = Some(t.task.clone());
        let task = toml::Value::try_from(&t.task).map_err(|e| format!("cannot serialise the resolved [task]: {e}"))?;
        value.as_table_mut().ok_or("the pipeline file is not a table")?.insert("task".into(), task);
    }
    let text = toml::to_string_pretty(&value).map_err(|e| format!("cannot serialise the resolved pipeline: {e}"))?;
    Ok(Resolved { path, pipeline, text, top })
}

/// A two-host run of `r` on `host`: the pipeline has `[hosts]` and runs in realtime.
pub fn check_host(r: &Resolved, host: rt_pipeline::hosts::Host, lockstep_asked: bool) -> Result<(), String> {
    let p = &r.pipeline;
    if p.hosts.is_none() {
        return Err(format!(
            "--host {}: pipeline {} has no [hosts] section (which services run off the robot, the link): it runs on one host",
            host.as_str(),
            p.name
        ));
    }
    if lockstep_asked || p.mode == Mode::Lockstep {
        return Err(rt_pipeline::hosts::lockstep_refusal(&p.name));
    }
    if host == rt_pipeline::hosts::Host::Offboard && p.hosts.as_ref().is_some_and(|h| h.offboard.is_empty()) {
        return Err(format!("--host offboard: pipeline {} has nothing off the robot (hosts.offboard is empty)", p.name));
    }
    // The top layer ([task]) stays in the robot's supervisor: it reads the scene there and its skill commands
    // (supervisor/control) cross to an off-board skill layer.
    Ok(())
}

/// The learned skills' folder when `[skills] hit_models_dir` is not given: the committed models.
pub const LEARNED_SKILLS_DIR: &str = "config/skills/learned";

/// `skills.backend = "hit"`: every `[hit] skills` entry becomes the ONNX model
/// `<skills.hit_models_dir>/<name>.onnx` (the scripted expert's script and parameters dropped; its
/// arm gains kept: the learned skill imitates an expert that ran with them), and the pipeline gets
/// what the models need from `<dir>/skills.toml` ([`apply_skills_manifest`]: camera size, command
/// source, chunk mode), so `--set skills.backend=hit` alone runs them. A key the user gave in `sets`
/// keeps the user's value (e.g. `--set hit.mode=\"blend\"` for an ablation).
fn resolve_skills_backend(value: &mut toml::Value, root: &Path, sets: &[String]) -> Result<(), String> {
    let Some(sel) = value.get("skills").and_then(|s| s.as_table()).cloned() else { return Ok(()) };
    let backend = sel.get("backend").and_then(|b| b.as_str()).unwrap_or("scripted").to_string();
    match backend.as_str() {
        "scripted" => return Ok(()),
        "hit" => {}
        other => return Err(format!("skills.backend: unknown backend '{other}' (scripted | hit)")),
    }
    let dir = sel.get("hit_models_dir").and_then(|d| d.as_str()).unwrap_or(LEARNED_SKILLS_DIR).to_string();
    let skills = value
        .get_mut("hit")
        .and_then(|h| h.get_mut("skills"))
        .and_then(|s| s.as_array_mut())
        .ok_or("skills.backend = \"hit\" needs [hit] skills to replace")?;
    for s in skills.iter_mut() {
        let t = s.as_table_mut().ok_or("[hit] skills: each entry must be a table")?;
        let name = t.get("name").and_then(|n| n.as_str()).ok_or("[hit] skills: an entry without a name")?.to_string();
        let model = format!("{dir}/{name}.onnx");
        if !root.join(&model).exists() {
            return Err(format!(
                "skills.backend = \"hit\": no learned model {model} for skill `{name}` (make them with scripts/hit/train_skills.py from demonstrations: scripts/eval … --record-demos DIR)"
            ));
        }
        t.retain(|k, _| k == "name" || k.starts_with("arm_"));
        t.insert("backend".into(), toml::Value::String("onnx".into()));
        t.insert("model".into(), toml::Value::String(model));
    }
    let user_keys: Vec<&str> = sets.iter().filter_map(|s| s.split_once('=')).map(|(k, _)| k.trim()).collect();
    apply_skills_manifest(value, &root.join(&dir), &user_keys)
}

/// `<dir>/skills.toml` (written by scripts/hit/train_skills.py beside the models): its `[set]`
/// table, dotted pipeline keys → values (e.g. `"cameras.width_px" = 128`, `"tracker.command_source"
/// = "skill"`), applied over the pipeline except the keys in `user_keys` (given with --set). A folder
/// without one changes nothing more: the hit service still checks each model's contract against the
/// pipeline and names any mismatch.
fn apply_skills_manifest(value: &mut toml::Value, dir: &Path, user_keys: &[&str]) -> Result<(), String> {
    let path = dir.join("skills.toml");
    let Ok(text) = std::fs::read_to_string(&path) else { return Ok(()) };
    let m: toml::Table = toml::from_str(&text).map_err(|e| format!("{}: TOML syntax error: {e}", path.display()))?;
    let Some(set) = m.get("set") else { return Ok(()) };
    let set = set.as_table().ok_or_else(|| format!("{}: `set` must be a table of dotted pipeline keys", path.display()))?;
    for (k, v) in set.iter().filter(|(k, _)| !user_keys.contains(&k.as_str())) {
        apply_set(value, &format!("{k}={v}")).map_err(|e| format!("{}: set {k}: {e}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    #[test]
    fn shipped_pipelines_resolve() {
        for name in ["walk-rlgym", "walk-g1", "stand-g1", "dance-g1"] {
            let r = resolve(&root(), name, &[], None, None).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(r.pipeline.name, name);
        }
    }

    #[test]
    fn defaults_match_the_contract() {
        let d = |n: &str| resolve(&root(), n, &[], None, None).unwrap().pipeline.duration_s;
        assert_eq!((d("walk-rlgym"), d("walk-g1"), d("stand-g1"), d("dance-g1")), (20.0, 15.0, 30.0, 10.0));
    }

    #[test]
    fn set_and_flags_apply_and_unknown_keys_fail() {
        let r = resolve(
            &root(),
            "walk-g1",
            &["pd.watchdog.hold_ms=50".into(), "pd.watchdog.damp_ms=200".into()],
            Some(3.0),
            Some(Mode::Realtime),
        )
        .unwrap();
        assert_eq!(r.pipeline.pd.watchdog.damp_ms, 200.0);
        assert_eq!(r.pipeline.duration_s, 3.0);
        assert_eq!(r.pipeline.mode, Mode::Realtime);
        let e = resolve(&root(), "walk-g1", &["pd.watchdog.hold=50".into()], None, None).err().unwrap();
        assert!(e.contains("pd.watchdog") && e.contains("hold"), "{e}");
        let e = resolve(&root(), "walk-g1", &["pd.watchdog.hold_ms=\"soon\"".into()], None, None).err().unwrap();
        assert!(e.contains("hold_ms"), "{e}");
        assert!(resolve(&root(), "no-such", &[], None, None).err().unwrap().contains("walk-g1"));
    }

    #[test]
    fn a_two_host_run_needs_hosts_realtime_and_something_off_the_robot() {
        use rt_pipeline::hosts::Host;
        let r = |p: &str, sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            resolve(&root(), p, &sets, None, Some(Mode::Realtime)).expect("resolves")
        };
        let e = check_host(&r("walk-g1", &[]), Host::Robot, false).unwrap_err();
        assert!(e.contains("no [hosts] section"), "{e}");
        let e = check_host(&r("hit-g1", &[]), Host::Robot, true).unwrap_err();
        assert!(e.contains("two-host runs are realtime"), "{e}");
        let e = check_host(&r("hit-g1", &["hosts.offboard=[]"]), Host::Offboard, false).unwrap_err();
        assert!(e.contains("hosts.offboard is empty"), "{e}");
        check_host(&r("hit-g1", &[]), Host::Offboard, false).unwrap();
        check_host(&r("task-g1", &["hosts.offboard=[\"hit\",\"top\"]"]), Host::Robot, false).unwrap();
    }

    #[test]
    fn skills_backend_hit_swaps_in_the_learned_models() {
        let dir = std::env::temp_dir().join(format!("g1rt-skills-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let d = format!("skills.hit_models_dir=\"{}\"", dir.display());
        let e = resolve(&root(), "task-g1", &["skills.backend=hit".into(), d.clone()], None, None).err().unwrap();
        assert!(e.contains("no learned model") && e.contains("train_skills.py"), "{e}");
        let e = resolve(&root(), "task-g1", &["skills.backend=learned".into()], None, None).err().unwrap();
        assert!(e.contains("unknown backend 'learned'"), "{e}");
        let names: Vec<String> =
            resolve(&root(), "task-g1", &[], None, None).unwrap().pipeline.hit.unwrap().skills.iter().map(|s| s.name.clone()).collect();
        for n in &names {
            std::fs::write(dir.join(format!("{n}.onnx")), b"").unwrap();
        }
        let r = resolve(&root(), "task-g1", &["skills.backend=hit".into(), d], None, None).unwrap();
        let v: toml::Value = toml::from_str(&r.text).unwrap();
        let skills = v["hit"]["skills"].as_array().unwrap();
        assert_eq!(skills.len(), names.len());
        for (s, n) in skills.iter().zip(&names) {
            assert_eq!(s["model"].as_str().unwrap(), dir.join(format!("{n}.onnx")).display().to_string());
            assert_eq!(s["backend"].as_str(), Some("onnx"));
            assert!(s.get("script").is_none() && s.get("params").is_none());
        }
        // The folder's skills.toml sets what the models need.
        std::fs::write(
            dir.join("skills.toml"),
            "[set]\n\"cameras.width_px\" = 128\n\"cameras.height_px\" = 96\n\"tracker.command_source\" = \"skill\"\n",
        )
        .unwrap();
        let r =
            resolve(&root(), "task-g1", &["skills.backend=hit".into(), format!("skills.hit_models_dir=\"{}\"", dir.display())], None, None)
                .unwrap();
        let c = r.pipeline.cameras.unwrap();
        assert_eq!((c.width_px, c.height_px), (128, 96));
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn skills_backend_hit_alone_takes_the_committed_models() {
        // config/skills/learned holds push, pick, place and the skills.toml that made them (README there).
        let r = resolve(&root(), "task-g1", &["skills.backend=hit".into()], None, None).unwrap();
        let v: toml::Value = toml::from_str(&r.text).unwrap();
        let skills = v["hit"]["skills"].as_array().unwrap();
        assert_eq!(skills.len(), 3);
        for s in skills {
            assert!(s["model"].as_str().unwrap().starts_with(LEARNED_SKILLS_DIR), "{s}");
            assert!(s.get("arm_kp_nm_rad").is_some(), "the expert's arm gains are kept: {s}");
        }
        let c = r.pipeline.cameras.unwrap();
        assert_eq!((c.width_px, c.height_px), (64, 48), "skills.toml sets the size the models were trained at");
        assert_eq!(v["tracker"]["command_source"].as_str(), Some("skill"));
        assert_eq!(v["hit"]["mode"].as_str(), Some("temporal_ensemble"));
        // A key given with --set keeps the user's value; the manifest's others still apply.
        let r = resolve(&root(), "task-g1", &["skills.backend=hit".into(), "hit.mode=\"blend\"".into()], None, None).unwrap();
        let v: toml::Value = toml::from_str(&r.text).unwrap();
        assert_eq!(v["hit"]["mode"].as_str(), Some("blend"));
        assert_eq!(v["cameras"]["width_px"].as_integer(), Some(64));
    }
}
