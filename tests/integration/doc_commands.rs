//! Every shell command in README.md, docs/*.md and jobs/README.md runs as
//! written (issue 23).
//!
//! Extraction: the lines of fenced blocks marked sh, bash, shell or console
//! (console: only the `$ ` lines), and of unmarked fenced blocks and
//! indented blocks those lines that start with a command (`brickcast SUB`,
//! `$B SUB`, `target/release/...`, `mpirun`, `bash`, `mkdir`, an assignment
//! `B=...`, ...). Backslash-continued lines are joined, a line that leaves a
//! quote, a `for ... do` or a trailing `&&`/`|` open takes the next ones, a
//! leading `$ ` prompt and `# comments` (outside quotes) are dropped.
//! Assignment-only lines (`B=target/release/brickcast`) are not commands:
//! they stay in effect for the rest of their block.
//!
//! Each block runs in its own scratch directory,
//! `target/doc-run/<n>/work`, where `docs`, `jobs`, `src`, `tests`, `target`,
//! `Cargo.toml`, ... are links to the repository's, `bench` a directory of
//! links with a copy of `bench/results` (the job scripts write there), and
//! `target/doc-run/<n>/shared` a link to the shared data, so `../shared/...`
//! resolves as from the repository root while outputs land in scratch. Each
//! command is one `bash -e -o pipefail` script (the block's assignments
//! before it) with `target/release` first on the PATH, a time limit (its
//! process group is killed: a hang fails) and `TMPDIR` in scratch. A
//! command that fails ends its block (later commands may need its outputs).
//!
//! Commands that cannot run here are in [`EXCLUDED`], each with its reason
//! and the number of commands it matches: a changed count (in particular 0:
//! a stale entry) fails the test, so the list cannot grow silently.

use std::collections::BTreeSet;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const REPO: &str = env!("CARGO_MANIFEST_DIR");

/// How an exclusion or a time limit names commands: by their text with
/// whitespace runs made one space (what the failure messages print).
#[derive(Debug, Clone, Copy)]
enum Pat {
    Exact(&'static str),
    Prefix(&'static str),
    Contains(&'static str),
}

impl Pat {
    /// `exact`, `prefix`*, *`part`*
    fn short(&self) -> String {
        match self {
            Pat::Exact(s) => format!("`{s}`"),
            Pat::Prefix(s) => format!("`{}`*", s.trim_end()),
            Pat::Contains(s) => format!("*`{}`*", s.trim()),
        }
    }

    fn matches(&self, cmd: &str) -> bool {
        match self {
            Pat::Exact(s) => cmd == *s,
            Pat::Prefix(s) => cmd.starts_with(s),
            Pat::Contains(s) => cmd.contains(s),
        }
    }
}

struct Exclusion {
    /// A document, or `*`: any.
    file: &'static str,
    pat: Pat,
    /// How many extracted commands the entry matches, exactly.
    count: usize,
    reason: &'static str,
}

/// The one list of documented commands that are not run, with why.
const EXCLUDED: &[Exclusion] = &[
    Exclusion {
        file: "docs/python.md",
        pat: Pat::Prefix("target/brickcast-venv/bin/pip install ."),
        count: 1,
        reason: "builds the wheel with maturin (a nested cargo build of the repository, minutes); jobs/test.sh \
                 installs the package the same way into target/pyvenv and tests/python runs it",
    },
    Exclusion {
        file: "docs/python.md",
        pat: Pat::Prefix("target/pyvenv/bin/python bench/from_yt.py"),
        count: 2,
        reason: "a benchmark (yt's renders take seconds a round), and jobs/test.sh installs the package into \
                 target/pyvenv only after cargo test",
    },
    Exclusion {
        file: "docs/python.md",
        pat: Pat::Exact("mpirun -np 4 target/pyvenv/bin/python script.py"),
        count: 1,
        reason: "script.py is the example above it, saved by the reader; tests/python/test_mpi.py runs such \
                 scripts under mpirun -np 1 to 3",
    },
    Exclusion {
        file: "README.md",
        pat: Pat::Exact("bash jobs/demo.sh"),
        count: 1,
        reason: "installs ffmpeg with apt-get and runs cargo build: a nested build of the repository",
    },
    Exclusion {
        file: "README.md",
        pat: Pat::Exact("bash jobs/test.sh"),
        count: 1,
        reason: "the whole test suite, this test included (recursive)",
    },
    Exclusion {
        file: "README.md",
        pat: Pat::Prefix("srun -n 64 -c 8 target/release/brickcast render run/DD0018/DD0018 "),
        count: 1,
        reason: "Slurm allocation of 64 tasks; run/DD0018 is an illustrative run directory",
    },
    Exclusion {
        file: "*",
        pat: Pat::Contains(" DATASET ["),
        count: 6,
        reason: "synopses (docs/usage.md, brickcast tf): DATASET, OUT.png and [optional] flags are placeholders",
    },
    Exclusion {
        file: "docs/usage.md",
        pat: Pat::Prefix("brickcast render|movie --scene FILE.toml "),
        count: 1,
        reason: "synopsis of --scene (placeholders)",
    },
    Exclusion {
        file: "*",
        pat: Pat::Exact("brickcast scaling report RESULTS... -o DIR"),
        count: 2,
        reason: "synopsis of brickcast scaling report (docs/usage.md, docs/tuning.md; placeholders)",
    },
    Exclusion {
        file: "*",
        pat: Pat::Prefix("brickcast scaling predict --calibrate RESULTS... "),
        count: 2,
        reason: "synopsis of brickcast scaling predict (docs/usage.md, docs/tuning.md; placeholders)",
    },
    Exclusion {
        file: "jobs/README.md",
        pat: Pat::Prefix("bash jobs/local/strong.sh "),
        count: 1,
        reason: "a benchmark sweep: 9 renders at 1024^2 (minutes on 2 cores)",
    },
    Exclusion {
        file: "jobs/README.md",
        pat: Pat::Prefix("bash jobs/local/weak.sh "),
        count: 1,
        reason: "a benchmark sweep: 9 renders up to 1024^2 (minutes on 2 cores)",
    },
    Exclusion {
        file: "jobs/README.md",
        pat: Pat::Prefix("bash jobs/local/hybrid.sh "),
        count: 1,
        reason: "a benchmark sweep: 15 renders at 1024^2 (minutes on 2 cores)",
    },
    Exclusion {
        file: "jobs/README.md",
        pat: Pat::Prefix("bash jobs/slurm/"),
        count: 6,
        reason: "the single-node Slurm: apt-get installs slurm-wlm and munge, starts daemons, sweeps for minutes",
    },
    Exclusion {
        file: "jobs/README.md",
        pat: Pat::Prefix("sbatch "),
        count: 2,
        reason: "needs the Slurm cluster (jobs/slurm/cluster.sh start)",
    },
    Exclusion {
        file: "jobs/README.md",
        pat: Pat::Exact("bash jobs/local/smoke.sh --bin BIN"),
        count: 1,
        reason: "a record of an earlier sweep: BIN was a copy of the binary that no longer exists",
    },
    Exclusion {
        file: "jobs/README.md",
        pat: Pat::Prefix("for k in strong weak hybrid; do bash jobs/local/$k.sh --bin BIN "),
        count: 1,
        reason: "a record of an earlier sweep (BIN, see above); the sweeps take ~3 minutes",
    },
];

/// Commands allowed more than [`DEFAULT_LIMIT_S`].
const LIMITS: &[(&str, Pat, f64)] = &[];

const DEFAULT_LIMIT_S: f64 = 60.0;

/// The documents whose commands are run, relative to the repository.
fn doc_files() -> Vec<String> {
    let mut docs: Vec<String> = std::fs::read_dir(Path::new(REPO).join("docs"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".md"))
        .map(|n| format!("docs/{n}"))
        .collect();
    docs.sort();
    let mut v = vec!["README.md".to_string()];
    v.extend(docs);
    v.push("jobs/README.md".to_string());
    v
}

#[derive(Debug, Clone)]
struct Cmd {
    line: usize,
    /// What bash runs (comments and prompts gone, continuations joined).
    script: String,
    /// One line, whitespace runs made one space.
    text: String,
    assignment: bool,
}

#[derive(Debug)]
struct Block {
    file: String,
    line: usize,
    cmds: Vec<Cmd>,
}

/// How a block's lines become commands.
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    /// sh/bash/shell: every line.
    Shell,
    /// console: the `$ ` lines.
    Console,
    /// unmarked or indented: the lines that start with a command.
    Detect,
}

/// The blocks of one markdown text that hold commands.
fn blocks(file: &str, text: &str) -> Vec<Block> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    let mut i = 0;
    let mut prev_blank = true;
    while i < lines.len() {
        let l = lines[i];
        let t = l.trim_start();
        if t.starts_with("```") || t.starts_with("~~~") {
            let ch = t.chars().next().unwrap();
            let fence_len = t.chars().take_while(|&c| c == ch).count();
            let indent = l.len() - t.len();
            let lang = t[fence_len..].split_whitespace().next().unwrap_or("").to_ascii_lowercase();
            let kind = match lang.as_str() {
                "sh" | "bash" | "shell" => Some(Kind::Shell),
                "console" => Some(Kind::Console),
                "" => Some(Kind::Detect),
                _ => None,
            };
            let start = i + 1;
            let mut body = Vec::new();
            i += 1;
            while i < lines.len() {
                let b = lines[i].trim_start();
                if b.starts_with(&ch.to_string().repeat(fence_len)) && b.trim_end().chars().all(|c| c == ch) {
                    break;
                }
                let raw = lines[i];
                let cut = raw.len() - raw.trim_start().len();
                body.push((i + 1, raw[cut.min(indent)..].to_string()));
                i += 1;
            }
            i += 1;
            prev_blank = false;
            if let Some(kind) = kind {
                let cmds = commands(&body, kind);
                if !cmds.is_empty() {
                    out.push(Block { file: file.to_string(), line: start, cmds });
                }
            }
            continue;
        }
        let indented = l.starts_with("    ") || l.starts_with('\t');
        if indented && prev_blank && !l.trim().is_empty() {
            let start = i + 1;
            let mut body = Vec::new();
            while i < lines.len()
                && (lines[i].starts_with("    ") || lines[i].starts_with('\t') || lines[i].trim().is_empty())
            {
                let raw = lines[i];
                let cut = if raw.starts_with('\t') { 1 } else { 4.min(raw.len()) };
                body.push((i + 1, raw[cut..].to_string()));
                i += 1;
            }
            prev_blank = false;
            let cmds = commands(&body, Kind::Detect);
            if !cmds.is_empty() {
                out.push(Block { file: file.to_string(), line: start, cmds });
            }
            continue;
        }
        prev_blank = l.trim().is_empty();
        i += 1;
    }
    out
}

/// What the scan of a (possibly partial) command found.
struct Scan {
    /// Comments removed, backslash-newlines removed.
    script: String,
    /// Top-level words; `;`, `|`, `&`, `(`, `)` runs are words of their own.
    words: Vec<String>,
    complete: bool,
}

/// A small POSIX-shell lexer: quotes, backslashes, comments, and whether
/// the text is a whole command (no open quote, loop, `if`, `case`, `{`,
/// trailing backslash or operator).
fn scan(src: &str) -> Scan {
    #[derive(PartialEq)]
    enum Q {
        None,
        Single,
        Double,
    }
    let chars: Vec<char> = src.chars().collect();
    let mut q = Q::None;
    let mut script = String::new();
    let mut words = Vec::new();
    let mut word = String::new();
    let mut quoted = false;
    let mut depth: i64 = 0;
    let mut dangling_backslash = false;
    let flush = |word: &mut String, quoted: &mut bool, words: &mut Vec<String>, depth: &mut i64| {
        if !word.is_empty() {
            if !*quoted {
                match word.as_str() {
                    "do" | "if" | "case" | "{" => *depth += 1,
                    "done" | "fi" | "esac" | "}" => *depth -= 1,
                    _ => {}
                }
            }
            words.push(std::mem::take(word));
        }
        *quoted = false;
    };
    let mut k = 0;
    while k < chars.len() {
        let c = chars[k];
        match q {
            Q::Single => {
                script.push(c);
                word.push(c);
                if c == '\'' {
                    q = Q::None;
                }
            }
            Q::Double => {
                if c == '\\' && k + 1 < chars.len() {
                    if chars[k + 1] == '\n' {
                        k += 2;
                        continue;
                    }
                    script.push(c);
                    script.push(chars[k + 1]);
                    word.push(c);
                    word.push(chars[k + 1]);
                    k += 2;
                    continue;
                }
                script.push(c);
                word.push(c);
                if c == '"' {
                    q = Q::None;
                }
            }
            Q::None => {
                if c == '\\' {
                    if k + 1 >= chars.len() {
                        dangling_backslash = true;
                        k += 1;
                        continue;
                    }
                    if chars[k + 1] == '\n' {
                        k += 2;
                        continue;
                    }
                    script.push(c);
                    script.push(chars[k + 1]);
                    word.push(c);
                    word.push(chars[k + 1]);
                    quoted = true;
                    k += 2;
                    continue;
                }
                if c == '#' && word.is_empty() {
                    while k < chars.len() && chars[k] != '\n' {
                        k += 1;
                    }
                    continue;
                }
                if c.is_whitespace() {
                    flush(&mut word, &mut quoted, &mut words, &mut depth);
                    script.push(c);
                } else if ";|&()".contains(c) {
                    flush(&mut word, &mut quoted, &mut words, &mut depth);
                    let mut op = String::new();
                    while k < chars.len() && ";|&()".contains(chars[k]) {
                        op.push(chars[k]);
                        script.push(chars[k]);
                        k += 1;
                    }
                    words.push(op);
                    continue;
                } else {
                    if c == '\'' {
                        q = Q::Single;
                        quoted = true;
                    } else if c == '"' {
                        q = Q::Double;
                        quoted = true;
                    }
                    script.push(c);
                    word.push(c);
                }
            }
        }
        k += 1;
    }
    let open_quote = q != Q::None;
    flush(&mut word, &mut quoted, &mut words, &mut depth);
    let trailing_op = matches!(words.last().map(String::as_str), Some("&&" | "||" | "|"));
    let complete = !open_quote && depth <= 0 && !dangling_backslash && !trailing_op;
    Scan { script: script.trim().to_string(), words, complete }
}

fn is_assignment_word(w: &str) -> bool {
    match w.split_once('=') {
        Some((name, _)) => {
            !name.is_empty()
                && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                && !name.starts_with(|c: char| c.is_ascii_digit())
        }
        None => false,
    }
}

/// Only assignments (`B=...`, `export X=...`): in effect for the block.
fn assignment_only(words: &[String]) -> bool {
    let w: Vec<&String> = words.iter().skip_while(|w| *w == "export").collect();
    !w.is_empty() && w.iter().all(|w| is_assignment_word(w))
}

const SUBCOMMANDS: [&str; 7] = ["render", "movie", "project", "info", "tf", "scaling", "help"];
const PROGRAMS: [&str; 16] = [
    "mpirun", "mpiexec", "srun", "sbatch", "bash", "sh", "python", "python3", "cargo", "mkdir", "ffmpeg", "jq",
    "export", "for", "cd", "rm",
];

/// Does this line (of an unmarked or indented block) start a command?
fn starts_command(line: &str) -> bool {
    let s = scan(line);
    let words = s.words;
    if words.is_empty() {
        return false;
    }
    if assignment_only(&words) {
        return true;
    }
    let mut rest = words.iter().skip_while(|w| is_assignment_word(w));
    let Some(first) = rest.next() else { return false };
    let brickcast = first == "brickcast" || first == "$B" || first.ends_with("target/release/brickcast");
    if brickcast {
        return rest.next().is_some_and(|w| SUBCOMMANDS.contains(&w.as_str()) || w.starts_with('-'));
    }
    PROGRAMS.contains(&first.as_str()) || first.starts_with("target/release/") || first.starts_with("./target/release/")
}

/// The commands of a block's lines.
fn commands(body: &[(usize, String)], kind: Kind) -> Vec<Cmd> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < body.len() {
        let (line, raw) = &body[i];
        let mut first = raw.trim_start().to_string();
        let prompt = first.starts_with("$ ");
        if prompt {
            first = first[2..].to_string();
        }
        let take = match kind {
            Kind::Shell => true,
            Kind::Console => prompt,
            Kind::Detect => starts_command(&first),
        };
        i += 1;
        if !take {
            continue;
        }
        let mut acc = first;
        let mut s = scan(&acc);
        while !s.complete && i < body.len() {
            acc.push('\n');
            acc.push_str(&body[i].1);
            i += 1;
            s = scan(&acc);
        }
        if s.words.is_empty() {
            continue; // a comment or a blank line
        }
        let text = s.script.split_whitespace().collect::<Vec<_>>().join(" ");
        out.push(Cmd { line: *line, assignment: assignment_only(&s.words), script: s.script, text });
    }
    out
}

struct Outcome {
    code: Option<i32>,
    output: String,
    secs: f64,
    timed_out: bool,
}

/// `bash -e -o pipefail -c script` in `dir`, killed (its process group)
/// after `limit_s`.
fn run_script(script: &str, dir: &Path, tmp: &Path, limit_s: f64) -> Outcome {
    use std::os::unix::process::CommandExt;
    use std::process::{Command, Stdio};
    let release = Path::new(REPO).join("target/release");
    let path = format!("{}:{}", release.display(), std::env::var("PATH").unwrap_or_default());
    let mut c = Command::new("bash");
    c.args(["-e", "-o", "pipefail", "-c", script])
        .current_dir(dir)
        .env("PATH", path)
        .env("TMPDIR", tmp)
        .env("NO_COLOR", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMPI_MCA_rmaps_base_oversubscribe", "1")
        .env("OMPI_MCA_btl", "self,vader,tcp")
        .env("OMPI_MCA_btl_tcp_if_include", "lo")
        .env("OMPI_MCA_oob_tcp_if_include", "lo")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0);
    let t = Instant::now();
    let mut child = c.spawn().expect("spawn bash");
    let reader = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut s = Vec::new();
            let _ = r.read_to_end(&mut s);
            String::from_utf8_lossy(&s).to_string()
        })
    };
    let out = reader(Box::new(child.stdout.take().unwrap()));
    let err = reader(Box::new(child.stderr.take().unwrap()));
    let mut timed_out = false;
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if t.elapsed().as_secs_f64() > limit_s {
            timed_out = true;
            // SAFETY: signalling our own child's process group.
            unsafe { libc::kill(-(child.id() as i32), libc::SIGKILL) };
            break child.wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let secs = t.elapsed().as_secs_f64();
    // A killed group's grandchildren may hold the pipes a little longer.
    let output = format!("{}{}", out.join().unwrap(), err.join().unwrap());
    Outcome { code: status.code(), output, secs, timed_out }
}

fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    let from = lines.len().saturating_sub(n);
    lines[from..].iter().map(|l| format!("    | {l}")).collect::<Vec<_>>().join("\n")
}

fn copy_dir_all(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir_all(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), &dst).unwrap();
        }
    }
}

/// `<root>/work`, laid out like the repository root; `<root>/shared` the
/// shared data; `<root>/tmp` the block's TMPDIR.
fn scratch(root: &Path, with_results: bool) -> (PathBuf, PathBuf) {
    use std::os::unix::fs::symlink;
    let repo = Path::new(REPO);
    let work = root.join("work");
    let tmp = root.join("tmp");
    std::fs::create_dir_all(&work).unwrap();
    std::fs::create_dir_all(&tmp).unwrap();
    symlink(crate::common::shared(), root.join("shared")).unwrap();
    for name in ["docs", "jobs", "src", "tests", "target", "Cargo.toml", "Cargo.lock", "README.md"] {
        symlink(repo.join(name), work.join(name)).unwrap();
    }
    let bench = work.join("bench");
    std::fs::create_dir(&bench).unwrap();
    for e in std::fs::read_dir(repo.join("bench")).unwrap().flatten() {
        let name = e.file_name();
        if name == "results" {
            if with_results {
                copy_dir_all(&e.path(), &bench.join("results"));
            } else {
                std::fs::create_dir(bench.join("results")).unwrap();
            }
        } else {
            symlink(e.path(), bench.join(&name)).unwrap();
        }
    }
    (work, tmp)
}

fn git_status() -> String {
    let mut c = std::process::Command::new("git");
    c.args(["status", "--porcelain", "--untracked-files=all"]).current_dir(REPO);
    let o = crate::common::output_bounded(c, 60.0);
    String::from_utf8_lossy(&o.stdout).to_string()
}

#[test]
fn every_documented_command_runs() {
    let t0 = Instant::now();
    let repo = Path::new(REPO);
    let bin = repo.join("target/release/brickcast");
    assert!(bin.exists(), "{} is absent: build with cargo build --release --bins first", bin.display());
    if crate::common::shared_path("reference/data/amr3.h5").is_none() {
        return;
    }
    let files = doc_files();
    let mut all: Vec<Block> = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(repo.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        all.extend(blocks(f, &text));
    }
    if std::env::var_os("DOC_COMMANDS_LIST").is_some() {
        for b in &all {
            for c in &b.cmds {
                println!("{}:{}{} {}", b.file, c.line, if c.assignment { " (assignment)" } else { "" }, c.text);
            }
        }
        return;
    }

    // The exclusions, each matching exactly its count.
    let mut counts = vec![0usize; EXCLUDED.len()];
    let excluded_by =
        |file: &str, text: &str| EXCLUDED.iter().position(|x| (x.file == "*" || x.file == file) && x.pat.matches(text));
    for b in &all {
        for c in b.cmds.iter().filter(|c| !c.assignment) {
            if let Some(k) = excluded_by(&b.file, &c.text) {
                counts[k] += 1;
            }
        }
    }
    let mut problems: Vec<String> = EXCLUDED
        .iter()
        .zip(&counts)
        .filter(|(x, &n)| n != x.count)
        .map(|(x, n)| {
            format!(
                "exclusion {:?} in {} matches {n} command(s), not {}{}",
                x.pat,
                x.file,
                x.count,
                if *n == 0 { " (stale: remove it)" } else { "" }
            )
        })
        .collect();
    let mut limit_used = vec![false; LIMITS.len()];

    let base = repo.join("target/doc-run");
    let _ = std::fs::remove_dir_all(&base);
    let before = git_status();
    let mut ran = 0usize;
    let mut ran_files = BTreeSet::new();
    let mut failures: Vec<String> = Vec::new();
    let mut timings: Vec<(f64, String)> = Vec::new();
    for (n, b) in all.iter().enumerate() {
        let runnable = b.cmds.iter().any(|c| !c.assignment && excluded_by(&b.file, &c.text).is_none());
        if !runnable {
            continue;
        }
        let with_results = b.cmds.iter().any(|c| c.script.contains("jobs/") || c.script.contains("bench/results"));
        let (work, tmp) = scratch(&base.join(n.to_string()), with_results);
        let mut assignments = String::new();
        let mut cmds = b.cmds.iter();
        while let Some(c) = cmds.next() {
            if c.assignment {
                assignments.push_str(&c.script);
                assignments.push('\n');
                continue;
            }
            if excluded_by(&b.file, &c.text).is_some() {
                continue;
            }
            let limit = LIMITS
                .iter()
                .enumerate()
                .find(|(_, (f, p, _))| *f == b.file && p.matches(&c.text))
                .map(|(k, (_, _, s))| {
                    limit_used[k] = true;
                    *s
                })
                .unwrap_or(DEFAULT_LIMIT_S);
            let script = format!("{assignments}{}\n", c.script);
            let o = run_script(&script, &work, &tmp, limit);
            ran += 1;
            ran_files.insert(b.file.clone());
            eprintln!("doc_commands: {}:{} {:.1} s: {}", b.file, c.line, o.secs, c.text);
            timings.push((o.secs, format!("{}:{}", b.file, c.line)));
            if o.timed_out || o.code != Some(0) {
                let why = if o.timed_out {
                    format!("hung: killed after {limit} s")
                } else {
                    format!("exit {}", o.code.map_or("by a signal".to_string(), |c| c.to_string()))
                };
                let skipped: Vec<String> = cmds
                    .by_ref()
                    .filter(|c| !c.assignment && excluded_by(&b.file, &c.text).is_none())
                    .map(|c| format!("{}:{}", b.file, c.line))
                    .collect();
                failures.push(format!(
                    "{}:{}: {why} ({:.1} s, in {})\n  $ {}\n  output's tail:\n{}{}",
                    b.file,
                    c.line,
                    o.secs,
                    work.display(),
                    c.text,
                    tail(&o.output, 15),
                    if skipped.is_empty() {
                        String::new()
                    } else {
                        format!("\n  not run after it (same block): {}", skipped.join(", "))
                    }
                ));
                break;
            }
        }
    }
    let after = git_status();
    if after != before {
        problems.push(format!(
            "the commands changed the repository (outputs must land in scratch):\nbefore:\n{before}after:\n{after}"
        ));
    }
    for (k, used) in limit_used.iter().enumerate() {
        if !used {
            problems.push(format!("time limit {:?} in {} matches no command (stale)", LIMITS[k].1, LIMITS[k].0));
        }
    }
    timings.sort_by(|a, b| b.0.total_cmp(&a.0));
    let slowest: Vec<String> = timings.iter().take(5).map(|(s, w)| format!("{w} {s:.1} s")).collect();
    for x in EXCLUDED {
        println!("doc_commands: excluded {} {} (x{}): {}", x.file, x.pat.short(), x.count, x.reason);
    }
    let short: Vec<String> = EXCLUDED
        .iter()
        .map(|x| {
            format!(
                "{} {}{}",
                x.file,
                x.pat.short(),
                if x.count > 1 { format!(" x{}", x.count) } else { String::new() }
            )
        })
        .collect();
    println!(
        "doc_commands: ran {ran} commands from {} files; excluded {}: {}",
        ran_files.len(),
        counts.iter().sum::<usize>(),
        short.join("; ")
    );
    println!("doc_commands: {:.1} s in all; slowest: {}", t0.elapsed().as_secs_f64(), slowest.join(", "));
    failures.extend(problems);
    assert!(
        failures.is_empty(),
        "{} documented command(s) or check(s) failed:\n\n{}",
        failures.len(),
        failures.join("\n\n")
    );
}

#[test]
fn the_extraction_handles_continuations_comments_and_loops() {
    let doc = "text\n\n```sh\nB=target/release/brickcast\n$ $B render demo \\\n   --tf \"a # b\" -o x.png   # a comment\nfor P in 1 2; do\n  echo $P\ndone\n# only a comment\n```\n\nprose\n\n    brickcast render demo -o y.png && $B info demo\n    output line\n\n```\nbrickcast raycast bench: 12 M samples/s\nP=1 T=2 brick 8\n$B tf demo\n```\n\n```toml\nbrickcast = 1\n```\n";
    let b = blocks("x.md", doc);
    assert_eq!(b.len(), 3);
    let t: Vec<(usize, &str, bool)> = b[0].cmds.iter().map(|c| (c.line, c.text.as_str(), c.assignment)).collect();
    assert_eq!(
        t,
        vec![
            (4, "B=target/release/brickcast", true),
            (5, "$B render demo --tf \"a # b\" -o x.png", false),
            (7, "for P in 1 2; do echo $P done", false),
        ]
    );
    assert_eq!(b[0].cmds[2].script, "for P in 1 2; do\n  echo $P\ndone");
    assert_eq!(b[1].cmds.len(), 1);
    assert_eq!(b[1].cmds[0].text, "brickcast render demo -o y.png && $B info demo");
    assert_eq!(b[1].line, 15);
    assert_eq!(b[2].cmds.len(), 1);
    assert_eq!(b[2].cmds[0].text, "$B tf demo");
}
