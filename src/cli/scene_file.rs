//! TOML scene files: `brickcast render --scene FILE.toml` and
//! `brickcast movie --scene FILE.toml`; `--dump-scene FILE.toml` writes
//! the scene that the given flags describe (docs/scene.md).
//!
//! A scene file holds the command's flags as keys, grouped in tables:
//! `[data]`, `[camera]`, `[render]`, `[output]` and, for movies, `[movie]`
//! with `[[movie.keyframe]]` tables. A key is the flag's name
//! (`samples_per_cell` or `samples-per-cell` for `--samples-per-cell`), a
//! value is what the flag takes: a string, a number, `true` for a switch,
//! or an array for a vector (`normal = [1, 1, 1]`) or a resolution
//! (`resolution = [512, 256]`). The file becomes flags in front of the
//! command line's, so flags given beside `--scene` override its values
//! (a switch set in the file cannot be unset by a flag).
//!
//! The scene value itself is the library's [`crate::settings::RenderSettings`]
//! (plus [`crate::settings::MovieSettings`]): a file is only one way to
//! build it.

use crate::error::{Error, Result};
use crate::motion::Keyframe;
use glam::DVec3;
use std::path::{Path, PathBuf};

/// Which table each key belongs to (keys of no table here are `[render]`'s).
const SECTIONS: &[(&str, &[&str])] = &[
    ("data", &["dataset", "field", "max_level", "no_ghost", "format", "brick_size", "threads", "io", "metrics"]),
    (
        "camera",
        &[
            "center",
            "normal",
            "north",
            "width",
            "depth",
            "resolution",
            "lens",
            "position",
            "fov",
            "near",
            "far",
            "yt_lens",
            "stereo",
            "eye_separation",
        ],
    ),
    (
        "output",
        &[
            "output",
            "raw",
            "tf_plot",
            "exr",
            "metadata",
            "sigma_clip",
            "display_max",
            "png16",
            "clip_channels",
            "tile_size",
            "mp4",
            "no_mp4",
            "mp4_timeout",
        ],
    ),
    ("movie", &["frames", "orbit", "zoom", "fps", "frame_groups", "frame_exposure", "keyframe"]),
    (
        "render",
        &[
            "log",
            "linear",
            "bounds",
            "tf",
            "tf_file",
            "grey_opacity",
            "light",
            "light_dir",
            "light_rgb",
            "yt_light",
            "samples_per_cell",
            "path_unit",
            "no_skip_empty",
            "no_early_termination",
            "termination",
            "preintegrate",
            "composite",
        ],
    ),
    ("annotate", &["draw_domain", "draw_grids", "draw_axes", "line_width", "line_alpha", "colorbar"]),
    ("project", &["weight", "method", "interpolate", "fits", "cmap"]),
];

/// Keys written as arrays of numbers.
const VECTORS: &[&str] = &["center", "normal", "north", "position", "width", "bounds", "light_dir", "light_rgb"];

/// Flags that are not scene values.
const NOT_IN_SCENES: &[&str] =
    &["scene", "dump_scene", "scene_dataset", "no_scene_outputs", "frame", "help", "version"];

/// Keys that name output files. A scene file's are written only when the
/// run renders (not for `--dump-scene` alone, not with `--no-scene-outputs`);
/// a `--metadata` sidecar's never (they are the earlier run's files).
const OUTPUT_PATHS: &[&str] = &["output", "raw", "tf_plot", "exr", "metadata", "mp4", "fits"];

/// Largest scene file (or `--metadata` sidecar) read, and its longest line.
const MAX_SCENE_BYTES: u64 = 1 << 20;
const MAX_LINE_BYTES: usize = 64 << 10;

/// Longest value of a key (a string, or the numbers of an array, as text)
/// a scene may hold (messages echo values cut short: [`crate::error::echo`]).
const MAX_VALUE_CHARS: usize = 64 << 10;

fn section_of(key: &str) -> Option<&'static str> {
    SECTIONS.iter().find(|(_, keys)| keys.contains(&key)).map(|(s, _)| *s)
}

/// A scene file read for a command: the flags it stands for, its keyframes,
/// and where each key is (for messages).
#[derive(Debug, Clone)]
pub struct SceneFile {
    pub path: PathBuf,
    /// A `--metadata` sidecar (JSON) rather than a TOML scene file.
    pub sidecar: bool,
    /// Flags (and values) in the order of the file, its outputs left out.
    pub args: Vec<String>,
    /// The file's output flags (and values): `-o`, `--raw`, `--exr`...
    pub outputs: Vec<String>,
    pub keyframes: Vec<Keyframe>,
    /// (flag, "table.key", line) of every key.
    keys: Vec<(String, String, usize)>,
}

/// The 1-based line of `key` in table `section` of `text` (0 if not found).
fn line_of(text: &str, section: &str, key: &str) -> usize {
    let mut in_section = false;
    for (i, l) in text.lines().enumerate() {
        let t = l.trim();
        if t.starts_with('[') {
            let name = t.trim_start_matches('[').trim_end_matches(']').trim();
            in_section = name == section;
            continue;
        }
        let k = t.split('=').next().unwrap_or("").trim().replace('-', "_");
        if in_section && t.contains('=') && k == key {
            return i + 1;
        }
    }
    0
}

fn as_flag_value(key: &str, v: &toml::Value) -> std::result::Result<String, String> {
    use toml::Value;
    let num = |x: &Value| match x {
        Value::Integer(i) => Ok(i.to_string()),
        Value::Float(f) => Ok(format!("{f:?}")),
        other => Err(format!("expected a number, found {}", other.type_str())),
    };
    match v {
        Value::String(s) => Ok(s.clone()),
        Value::Integer(_) | Value::Float(_) => num(v),
        Value::Array(a) if key == "resolution" && a.len() == 2 => Ok(format!("{}x{}", num(&a[0])?, num(&a[1])?)),
        Value::Array(a) => Ok(a.iter().map(num).collect::<std::result::Result<Vec<_>, _>>()?.join(",")),
        other => Err(format!("expected a value for --{}, found {}", key.replace('_', "-"), other.type_str())),
    }
}

fn vec3(v: &toml::Value) -> Option<DVec3> {
    let a = v.as_array()?;
    let f: Vec<f64> = a.iter().map(|x| x.as_float().or(x.as_integer().map(|i| i as f64))).collect::<Option<_>>()?;
    (f.len() == 3).then(|| DVec3::new(f[0], f[1], f[2]))
}

impl SceneFile {
    /// Read `path` for the subcommand `cmd` (its arguments say which keys
    /// exist and which are switches).
    pub fn load(path: &Path, cmd: &clap::Command) -> Result<SceneFile> {
        let sidecar = path.extension().is_some_and(|e| e == "json");
        let bad = |line: usize, m: String| {
            Error::invalid(format!("scene {}{}: {m}", path.display(), where_in(sidecar, line)))
        };
        let meta = std::fs::metadata(path).map_err(|e| bad(0, format!("cannot read: {e}")))?;
        if !meta.is_file() || meta.len() > MAX_SCENE_BYTES {
            return Err(bad(0, format!("not a regular file of at most {} MiB", MAX_SCENE_BYTES >> 20)));
        }
        let mut text = std::fs::read_to_string(path).map_err(|e| bad(0, format!("cannot read: {e}")))?;
        // Parsing costs about 100 bytes of memory a byte of text: long lines
        // (a huge array) are refused before it, with the line's length only.
        if let Some((i, l)) = text.lines().enumerate().find(|(_, l)| l.len() > MAX_LINE_BYTES) {
            return Err(Error::invalid(format!(
                "scene {} line {}: {} bytes long (at most {MAX_LINE_BYTES} a line)",
                path.display(),
                i + 1,
                l.len()
            )));
        }
        // A run's `--metadata` sidecar: its `scene` entry is the scene file.
        if sidecar {
            let v: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| Error::invalid(format!("scene {} line {}: not JSON: {e}", path.display(), e.line())))?;
            text = v
                .get("scene")
                .and_then(|s| s.as_str())
                .ok_or_else(|| {
                    bad(0, "a JSON scene must be a brickcast --metadata sidecar with a \"scene\" entry".into())
                })?
                .to_string();
        }
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            let line = e.span().map(|s| text[..s.start.min(text.len())].lines().count().max(1)).unwrap_or(0);
            bad(line, e.message().lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(": "))
        })?;
        let mut out = SceneFile {
            path: path.to_path_buf(),
            sidecar,
            args: Vec::new(),
            outputs: Vec::new(),
            keyframes: Vec::new(),
            keys: Vec::new(),
        };
        let mut seen: Vec<(String, String)> = Vec::new();
        for (section, body) in &table {
            let Some(body) = body.as_table() else {
                return Err(bad(
                    line_of(&text, "", section),
                    format!("'{section}' must be a table: [data], [camera], [render], [annotate], [output], [movie] or [project]"),
                ));
            };
            if !SECTIONS.iter().any(|(s, _)| s == section) {
                return Err(bad(
                    0,
                    format!("unknown table [{section}]: use [data], [camera], [render], [annotate], [output], [movie]"),
                ));
            }
            for (raw_key, v) in body {
                let key = raw_key.replace('-', "_");
                let line = line_of(&text, section, &key);
                let here = format!("{section}.{raw_key}");
                // `samples-per-cell` and `samples_per_cell` are one key.
                if let Some((_, first)) = seen.iter().find(|(k, _)| *k == key) {
                    return Err(bad(line, format!("'{here}' and '{first}' are the same setting: give it once")));
                }
                seen.push((key.clone(), here.clone()));
                if key == "keyframe" && section == "movie" {
                    out.keyframes = keyframes(v).map_err(|m| bad(line, format!("{here}: {m}")))?;
                    let kl = text.lines().position(|l| l.trim().starts_with("[[movie.keyframe]]")).map_or(0, |i| i + 1);
                    out.keys.push(("\0keyframe".into(), "movie.keyframe".into(), kl));
                    continue;
                }
                if section_of(&key) != Some(section.as_str()) || NOT_IN_SCENES.contains(&key.as_str()) {
                    let hint = match section_of(&key) {
                        Some(s) if !NOT_IN_SCENES.contains(&key.as_str()) => format!(" (it belongs in [{s}])"),
                        _ => String::new(),
                    };
                    return Err(bad(line, format!("unknown key '{here}'{hint}")));
                }
                if key == "dataset" {
                    let s = v.as_str().ok_or_else(|| bad(line, format!("{here}: expected a string")))?;
                    out.args.push(format!("--scene-dataset={s}"));
                    out.keys.push(("--scene-dataset".into(), here, line));
                    continue;
                }
                let Some(arg) = cmd.get_arguments().find(|a| a.get_id().as_str() == key) else {
                    return Err(bad(line, format!("'{here}' is not a setting of `brickcast {}`", cmd.get_name())));
                };
                let flag = format!("--{}", arg.get_long().unwrap_or(&key));
                let switch = matches!(arg.get_action(), clap::ArgAction::SetTrue);
                if switch {
                    match v.as_bool() {
                        Some(true) => out.args.push(flag.clone()),
                        Some(false) => {}
                        None => return Err(bad(line, format!("{here}: expected true or false"))),
                    }
                } else {
                    let s = as_flag_value(&key, v).map_err(|m| bad(line, format!("{here}: {m}")))?;
                    if s.len() > MAX_VALUE_CHARS {
                        return Err(bad(
                            line,
                            format!("{here}: a value of {} characters (at most {MAX_VALUE_CHARS})", s.len()),
                        ));
                    }
                    // FLAG=VALUE: a value may start with '-'.
                    if OUTPUT_PATHS.contains(&key.as_str()) {
                        out.outputs.push(format!("{flag}={s}"));
                    } else {
                        out.args.push(format!("{flag}={s}"));
                    }
                }
                out.keys.push((flag, here, line));
            }
        }
        Ok(out)
    }

    /// `msg` with each flag that came from this file named by its key and line.
    pub fn explain(&self, msg: &str) -> String {
        let mut m = msg.to_string();
        if m.contains("keyframe") {
            if let Some((_, _, line)) = self.keys.iter().find(|k| k.0 == "\0keyframe") {
                m = format!("{m} ([[movie.keyframe]] tables from scene {} line {line})", self.path.display());
            }
        }
        for (flag, key, line) in self.keys.iter().filter(|k| !k.0.starts_with('\0')) {
            // Longest flags first would matter only for prefixes; check the
            // character after the flag.
            let mut out = String::new();
            let mut rest = m.as_str();
            while let Some(i) = rest.find(flag.as_str()) {
                let after = rest[i + flag.len()..].chars().next();
                out.push_str(&rest[..i]);
                if after.is_some_and(|c| c.is_ascii_alphanumeric() || c == '-') {
                    out.push_str(flag);
                } else {
                    out.push_str(&format!("{key} (scene {}{})", self.path.display(), where_in(self.sidecar, *line)));
                }
                rest = &rest[i + flag.len()..];
            }
            out.push_str(rest);
            m = out;
        }
        m
    }
}

/// Where in a scene file a key is: its line, which for a `--metadata`
/// sidecar is a line of the scene its "scene" entry holds.
fn where_in(sidecar: bool, line: usize) -> String {
    match (sidecar, line) {
        (_, 0) => String::new(),
        (false, l) => format!(" line {l}"),
        (true, l) => format!(" (its \"scene\" entry, line {l})"),
    }
}

fn keyframes(v: &toml::Value) -> std::result::Result<Vec<Keyframe>, String> {
    let list = v.as_array().ok_or("expected [[movie.keyframe]] tables")?;
    let mut out = Vec::new();
    for (i, k) in list.iter().enumerate() {
        let t = k.as_table().ok_or(format!("keyframe {i}: expected a table"))?;
        for key in t.keys() {
            if !["t", "position", "focus", "up", "fov"].contains(&key.as_str()) {
                return Err(format!("keyframe {i}: unknown key '{key}' (t, position, focus, up, fov)"));
            }
        }
        let num = |name: &str| t.get(name).and_then(|x| x.as_float().or(x.as_integer().map(|i| i as f64)));
        let vecv = |name: &str| -> std::result::Result<Option<DVec3>, String> {
            match t.get(name) {
                None => Ok(None),
                Some(x) => vec3(x).map(Some).ok_or(format!("keyframe {i}: {name} must be three numbers")),
            }
        };
        out.push(Keyframe {
            t: num("t").ok_or(format!("keyframe {i}: t (a number) is required"))?,
            position: vecv("position")?.ok_or(format!("keyframe {i}: position is required"))?,
            focus: vecv("focus")?.ok_or(format!("keyframe {i}: focus is required"))?,
            up: vecv("up")?.unwrap_or(DVec3::Z),
            fov: match t.get("fov") {
                None => 60.0,
                Some(_) => num("fov").ok_or(format!("keyframe {i}: fov must be a number"))?,
            },
        });
    }
    Ok(out)
}

/// `argv` with `--scene FILE` expanded.
pub struct Expanded {
    /// The arguments the command runs with.
    pub argv: Vec<String>,
    /// The arguments a `--dump-scene` writes: those of the run plus the
    /// scene file's outputs that the run leaves out (a dump keeps them).
    pub dump_argv: Vec<String>,
    pub scene: Option<SceneFile>,
}

/// Expand `--scene FILE` in `argv` (`brickcast SUBCOMMAND ...`): the file's
/// flags go right after the subcommand, before the command line's own, so
/// those override them. The file's outputs are written only by a run that
/// renders: not with `--dump-scene` (which then only dumps, unless the
/// command line names outputs), not with `--no-scene-outputs`, and never
/// for a `--metadata` sidecar, whose outputs are the earlier run's files.
pub fn expand(argv: Vec<String>, cli: &clap::Command) -> Result<Expanded> {
    let unchanged = |argv: Vec<String>| Ok(Expanded { dump_argv: argv.clone(), argv, scene: None });
    let Some(sub) = argv.get(1).and_then(|s| cli.find_subcommand(s)) else { return unchanged(argv) };
    let mut path = None;
    let (mut dumping, mut no_outputs) = (false, false);
    for (i, a) in argv.iter().enumerate().skip(2) {
        if a == "--" {
            break;
        }
        if a == "--scene" {
            path = argv.get(i + 1).cloned();
        } else if let Some(p) = a.strip_prefix("--scene=") {
            path = Some(p.to_string());
        }
        dumping |= a == "--dump-scene" || a.starts_with("--dump-scene=");
        no_outputs |= a == "--no-scene-outputs";
    }
    let Some(path) = path else { return unchanged(argv) };
    let scene = SceneFile::load(Path::new(&path), sub)?;
    let with = |outputs: bool| {
        let mut out: Vec<String> = argv[..2].to_vec();
        out.extend(scene.args.iter().cloned());
        if outputs {
            out.extend(scene.outputs.iter().cloned());
        }
        out.extend(argv[2..].iter().cloned());
        out
    };
    let run_outputs = !scene.sidecar && !no_outputs && !dumping;
    Ok(Expanded { argv: with(run_outputs), dump_argv: with(!scene.sidecar && !no_outputs), scene: Some(scene) })
}

/// The scene file of the flags in `m` (the matches of subcommand `cmd`),
/// every setting written out, defaults included: running it with
/// `--scene` gives the same settings, so the same image bit for bit.
pub fn dump(m: &clap::ArgMatches, cmd: &clap::Command, keyframes: &[Keyframe]) -> String {
    let mut tables: Vec<(&str, Vec<String>)> = SECTIONS.iter().map(|(s, _)| (*s, Vec::new())).collect();
    let push = |tables: &mut Vec<(&str, Vec<String>)>, section: &str, line: String| {
        if let Some(t) = tables.iter_mut().find(|t| t.0 == section) {
            t.1.push(line);
        }
    };
    let dataset = m.get_one::<String>("dataset").or_else(|| m.get_one::<String>("scene_dataset"));
    if let Some(d) = dataset {
        push(&mut tables, "data", format!("dataset = {}", toml::Value::String(d.clone())));
    }
    for arg in cmd.get_arguments() {
        let id = arg.get_id().as_str();
        if NOT_IN_SCENES.contains(&id) || id == "dataset" {
            continue;
        }
        let Some(section) = section_of(id) else { continue };
        if matches!(arg.get_action(), clap::ArgAction::SetTrue) {
            if m.get_flag(id) {
                push(&mut tables, section, format!("{id} = true"));
            }
            continue;
        }
        let Some(raw) = m.get_raw(id).and_then(|mut r| r.next()) else { continue };
        let s = raw.to_string_lossy().into_owned();
        let value = if VECTORS.contains(&id) {
            let parts: Option<Vec<f64>> = s.split(',').map(|x| x.trim().parse().ok()).collect();
            match parts {
                Some(p) => format!("[{}]", p.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", ")),
                None => toml::Value::String(s).to_string(),
            }
        } else if id == "resolution" {
            match s.split_once(['x', 'X']) {
                Some((a, b)) if a.parse::<u64>().is_ok() && b.parse::<u64>().is_ok() => format!("[{a}, {b}]"),
                _ => s.parse::<u64>().map(|n| n.to_string()).unwrap_or_else(|_| toml::Value::String(s).to_string()),
            }
        } else if s.parse::<i64>().is_ok() || (s.parse::<f64>().is_ok_and(|f| f.is_finite()) && !s.contains(['x', 'X']))
        {
            s
        } else {
            toml::Value::String(s).to_string()
        };
        push(&mut tables, section, format!("{id} = {value}"));
    }
    let mut out = String::from("# brickcast scene (docs/scene.md)\n");
    for (name, lines) in &tables {
        if lines.is_empty() {
            continue;
        }
        out.push_str(&format!("\n[{name}]\n"));
        for l in lines {
            out.push_str(l);
            out.push('\n');
        }
    }
    for k in keyframes {
        out.push_str(&format!(
            "\n[[movie.keyframe]]\nt = {:?}\nposition = [{:?}, {:?}, {:?}]\nfocus = [{:?}, {:?}, {:?}]\nup = [{:?}, {:?}, {:?}]\nfov = {:?}\n",
            k.t, k.position.x, k.position.y, k.position.z, k.focus.x, k.focus.y, k.focus.z, k.up.x, k.up.y, k.up.z, k.fov
        ));
    }
    out
}

/// Write a scene file under the output rules (`output::plan`): the name
/// must end in `.toml`, the directory must exist, it may not be an input
/// (`inputs`: the scene read, the dataset, table files), and it appears
/// only complete (a temporary file renamed into place, removed on error).
pub fn write_scene(path: &Path, text: &str, inputs: &[PathBuf]) -> Result<()> {
    use crate::output::plan::{Kind, OutputPlan};
    let plan = OutputPlan::new(&[("--dump-scene", path, Kind::Toml)], inputs, std::process::id() as u64)?;
    let tmp = plan.tmp("--dump-scene").expect("planned").to_path_buf();
    let written = (|| -> std::io::Result<()> {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_data()
    })();
    match written {
        Ok(()) => plan.commit(),
        Err(e) => {
            plan.discard();
            Err(Error::Io { path: path.to_path_buf(), message: e.to_string() })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_belong_to_their_tables() {
        assert_eq!(section_of("fov"), Some("camera"));
        assert_eq!(section_of("max_level"), Some("data"));
        assert_eq!(section_of("tf"), Some("render"));
        assert_eq!(section_of("keyframe"), Some("movie"));
        assert_eq!(section_of("colorbar"), Some("annotate"));
        assert_eq!(section_of("samples-per-cell"), None);
        assert_eq!(section_of("nope"), None);
    }

    #[test]
    fn lines_are_found_in_their_table_whatever_the_key_spelling() {
        let text =
            "[camera]\nwidth = 1\n\n[render]\n# width = 3\nsamples-per-cell = 4\nwidth=2\n[[movie.keyframe]]\nt = 0\n";
        assert_eq!(line_of(text, "camera", "width"), 2);
        assert_eq!(line_of(text, "render", "width"), 7);
        assert_eq!(line_of(text, "render", "samples_per_cell"), 6);
        assert_eq!(line_of(text, "movie.keyframe", "t"), 9);
        assert_eq!(line_of(text, "data", "width"), 0);
        assert_eq!(where_in(false, 0), "");
        assert_eq!(where_in(true, 0), "");
        assert_eq!(where_in(false, 7), " line 7");
        assert_eq!(where_in(true, 7), " (its \"scene\" entry, line 7)");
    }

    #[test]
    fn values_become_flag_text() {
        let v = |s: &str| s.parse::<toml::Table>().unwrap().remove("k").unwrap();
        assert_eq!(as_flag_value("field", &v("k = 'density'")), Ok("density".into()));
        assert_eq!(as_flag_value("fov", &v("k = 3")), Ok("3".into()));
        // Floats keep their point: "1.0", not "1" (an integer flag refuses 1.0).
        assert_eq!(as_flag_value("width", &v("k = 1.0")), Ok("1.0".into()));
        assert_eq!(as_flag_value("resolution", &v("k = [512, 256]")), Ok("512x256".into()));
        assert_eq!(as_flag_value("center", &v("k = [1, 0.5, 2]")), Ok("1,0.5,2".into()));
        assert_eq!(as_flag_value("bounds", &v("k = [1, 2]")), Ok("1,2".into()));
        assert_eq!(
            as_flag_value("no_ghost", &v("k = { a = 1 }")),
            Err("expected a value for --no-ghost, found table".into())
        );
        assert_eq!(as_flag_value("center", &v("k = [1, 'a', 2]")), Err("expected a number, found string".into()));
        assert_eq!(vec3(&v("k = [1, 2.5, -3]")), Some(DVec3::new(1.0, 2.5, -3.0)));
        assert_eq!(vec3(&v("k = [1, 2]")), None);
        assert_eq!(vec3(&v("k = [1, 2, 'z']")), None);
        assert_eq!(vec3(&v("k = 1")), None);
    }

    #[test]
    fn keyframe_tables_take_defaults_and_name_what_is_wrong() {
        let movie = |s: &str| s.parse::<toml::Table>().unwrap()["movie"]["keyframe"].clone();
        let k = keyframes(&movie(
            "[[movie.keyframe]]\nt = 0\nposition = [0, -1, 0]\nfocus = [0, 0, 0]\n\
             [[movie.keyframe]]\nt = 2.5\nposition = [1, 0, 0]\nfocus = [0, 0, 0]\nup = [0, 1, 0]\nfov = 30\n",
        ))
        .unwrap();
        assert_eq!(k.len(), 2);
        assert_eq!((k[0].t, k[0].position, k[0].up, k[0].fov), (0.0, DVec3::new(0.0, -1.0, 0.0), DVec3::Z, 60.0));
        assert_eq!((k[1].t, k[1].up, k[1].fov), (2.5, DVec3::Y, 30.0));
        let err = |s: &str| keyframes(&movie(&format!("[[movie.keyframe]]\n{s}\n"))).unwrap_err();
        assert_eq!(err("t = 0\nfocus = [0, 0, 0]"), "keyframe 0: position is required");
        assert_eq!(err("position = [0, 0, 1]\nfocus = [0, 0, 0]"), "keyframe 0: t (a number) is required");
        assert_eq!(err("t = 0\nposition = [0, 1]\nfocus = [0, 0, 0]"), "keyframe 0: position must be three numbers");
        assert_eq!(
            err("t = 0\nposition = [0, 0, 1]\nfocus = [0, 0, 0]\nfov = 'wide'"),
            "keyframe 0: fov must be a number"
        );
        assert!(err("t = 0\nzoom = 2").starts_with("keyframe 0: unknown key 'zoom'"));
    }
}
