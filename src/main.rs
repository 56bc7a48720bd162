//! The `brickcast` binary: parse arguments, pick the transport, run one
//! command, report errors with their chain and exit non-zero (aborting the
//! MPI job when running under MPI, so no rank is left waiting).

use brickcast::cli::{scene_file, Cli, Command};
use brickcast::comm::{Comm, MpiComm, SingleComm};
use brickcast::telemetry::Telemetry;
use brickcast::{commands, settings};
use clap::FromArgMatches;

/// Exit status of a usage error: a flag, its value, a scene file or the
/// environment refused before anything is opened (docs/usage.md). Every
/// other failure exits 1; a signal N, 128 + N.
const USAGE: i32 = 2;

/// An error of the command line or scene file (exit [`USAGE`]).
#[derive(Debug)]
struct Usage(String);

impl std::fmt::Display for Usage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Usage {}

fn usage(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(Usage(e.to_string()))
}

/// A command with its flags validated.
enum Job<'a> {
    Info(&'a brickcast::cli::InfoArgs),
    Render(settings::RenderSettings),
    Movie(settings::RenderSettings, settings::MovieSettings),
    Project(settings::ProjectSettings),
    Tf(settings::TfSettings),
}

fn run(
    cli: &Cli,
    comm: &dyn Comm,
    scene: Option<&scene_file::SceneFile>,
    scene_text: Option<String>,
) -> anyhow::Result<()> {
    // Every flag is validated first: nothing, not even the thread pool, is
    // built from an unchecked value.
    let simd = brickcast::raycast::SimdChoice::from_env().map_err(usage)?.resolve();
    let (job, threads_req) = match &cli.command {
        Command::Render(a) => {
            let mut s = a.settings().map_err(usage)?;
            s.simd = simd;
            s.metadata.command = "render".into();
            s.metadata.scene = scene_text.clone();
            (Job::Render(s), a.data.threads)
        }
        Command::Project(a) => {
            let mut s = a.settings().map_err(usage)?;
            s.options.simd = simd;
            s.metadata.scene = scene_text.clone();
            (Job::Project(s), a.data.threads)
        }
        Command::Movie(a) => {
            let (mut r, mut m) = a.settings().map_err(usage)?;
            r.simd = simd;
            r.metadata.command = "movie".into();
            r.metadata.scene = scene_text.clone();
            if let Some(sc) = scene {
                m.keyframes = sc.keyframes.clone();
            }
            (Job::Movie(r, m), a.render.data.threads)
        }
        Command::Info(a) => (Job::Info(a), None),
        Command::Tf(a) => (Job::Tf(a.settings().map_err(usage)?), a.data.threads),
        // Run by main before MPI starts.
        Command::Scaling(_) => return Ok(()),
    };
    let outputs: Option<Vec<std::path::PathBuf>> = match &job {
        Job::Render(s) => Some(commands::render_outputs(s).into_iter().map(|o| o.1).collect()),
        Job::Project(s) => {
            Some([&s.output, &s.raw, &s.fits, &s.metadata.sidecar].into_iter().flatten().cloned().collect())
        }
        Job::Movie(s, _) => Some([&s.output, &s.raw].into_iter().flatten().cloned().collect()),
        Job::Tf(s) => Some([&s.output, &s.csv].into_iter().flatten().cloned().collect()),
        Job::Info(_) => None,
    };
    let dumping = match &cli.command {
        Command::Render(a) => a.dump_scene.is_some(),
        Command::Movie(a) => a.render.dump_scene.is_some(),
        _ => false,
    };
    if dumping && outputs.as_ref().is_some_and(|o| o.is_empty()) {
        return Ok(());
    }
    let quiet = match &job {
        Job::Render(s) | Job::Movie(s, _) => s.data.quiet,
        Job::Project(s) => s.data.quiet,
        Job::Tf(s) => s.data.quiet,
        Job::Info(_) => false,
    };
    if outputs.as_ref().is_some_and(|o| o.is_empty()) && !matches!(job, Job::Tf(_)) {
        return Err(usage("nothing to write: give -o OUT.png and/or --raw OUT.npy"));
    }
    let threads = brickcast::budget::threads_per_rank(threads_req, brickcast::budget::local_ranks());
    rayon::ThreadPoolBuilder::new().num_threads(threads).build_global()?;
    if comm.rank() == 0 {
        tracing::info!("{} rank(s) x {} thread(s); {}", comm.size(), threads, comm.describe());
    }
    // Rank 0 prints every rank's table and what was written.
    let report = |tel: &Telemetry| -> anyhow::Result<()> {
        let mut v = tel.to_vec();
        v.push(comm.rank() as f64);
        let rows = comm.gather(bytemuck::cast_slice(&v))?;
        if let Some(rows) = rows {
            let rows: Vec<Vec<f64>> = rows.iter().map(|r| bytemuck::pod_collect_to_vec(r)).collect();
            if quiet {
                return Ok(());
            }
            eprint!("{}", Telemetry::table(&rows));
            let what = if matches!(job, Job::Movie(..)) { "frames " } else { "" };
            for p in outputs.iter().flatten() {
                eprintln!("wrote {what}{}", p.display());
            }
        }
        Ok(())
    };
    match &job {
        Job::Info(a) => {
            if comm.rank() == 0 {
                let format = a.format.as_deref().map(str::parse).transpose()?;
                print!("{}", commands::info(&a.dataset, format, !a.no_extrema)?);
            }
        }
        Job::Render(s) => report(&commands::render(comm, s)?.telemetry)?,
        Job::Project(s) => report(&commands::project(comm, s)?.telemetry)?,
        Job::Movie(s, m) => report(&commands::movie(comm, s, m)?.telemetry)?,
        Job::Tf(s) => {
            let out = commands::tf_helper(comm, s)?;
            if comm.rank() == 0 {
                print!("{}", out.summary);
            }
            report(&out.telemetry)?
        }
    }
    Ok(())
}

/// `brickcast scaling ...`, which reads metrics files only (no MPI, no
/// thread pool): its error is one line and exit status 1.
fn scaling(args: &brickcast::cli::ScalingArgs) {
    if let Err(e) = brickcast::scaling::run(&args.into()) {
        brickcast::output::plan::temps::remove_all();
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// `list` in place of a colormap name (`project --cmap list`, `cmap=list`
/// in a `--tf` operation): print every name instead of running.
fn lists_colormaps(command: &Command) -> bool {
    use brickcast::transfer::{colormap::LIST, spec_lists_colormaps};
    let tf = |spec: &Option<String>| spec.as_deref().is_some_and(spec_lists_colormaps);
    match command {
        Command::Project(a) => a.cmap == LIST,
        Command::Render(a) => tf(&a.transfer.tf),
        Command::Movie(a) => tf(&a.render.transfer.tf),
        Command::Tf(a) => tf(&a.transfer.tf),
        Command::Info(_) | Command::Scaling(_) => false,
    }
}

/// Report `line` (rank 0 only under MPI: every rank fails alike) and end
/// the job: the MPI abort when there are other ranks.
fn fail(comm: &dyn Comm, line: &str, code: i32) -> ! {
    // The launcher's SIGTERM that follows an abort needs no second line.
    brickcast::output::plan::temps::mark_failing();
    if comm.rank() == 0 {
        eprintln!("{line}");
        if comm.size() > 1 {
            // The others meet the same bad input a moment later (later
            // still on a loaded node): the abort's SIGTERM should find
            // them failing quietly, not at work.
            std::thread::sleep(std::time::Duration::from_millis(700));
        }
    } else {
        // Let rank 0 report it and abort the job.
        std::thread::sleep(std::time::Duration::from_millis(2500));
    }
    if comm.size() > 1 {
        comm.abort(code);
    }
    std::process::exit(code)
}

/// Refuse the command line or its scene file: print `line` and exit
/// [`USAGE`]. This is found before MPI starts, so under a launcher every
/// rank finds it alike: MPI starts, and rank 0 alone prints it and ends the
/// job ([`fail`]), as with an error in the settings; every rank exits
/// non-zero.
fn refuse(line: &str) -> ! {
    if MpiComm::launched_by_mpi() {
        if let Ok(comm) = MpiComm::init() {
            fail(&comm, line, USAGE);
        }
    }
    eprintln!("{line}");
    std::process::exit(USAGE)
}

fn main() {
    brickcast::data::h5util::disable_file_locking();

    let command = brickcast::cli::command;
    let scene_file::Expanded { argv, dump_argv, scene } =
        match scene_file::expand(std::env::args().collect(), &command()) {
            Ok(x) => x,
            Err(e) => refuse(&format!("error: {e}")),
        };
    let matches = match command().try_get_matches_from(&argv) {
        Ok(m) => m,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                e.exit()
            }
            // One line: the error and clap's tip, without the usage block.
            let mut line = brickcast::cli::one_line(&e);
            // clap's tip for a value starting with '-' ("use '-- -1'") is
            // for positional arguments; an option takes it after '='.
            if let Some(i) = line.find("tip: to pass '") {
                // The value, and the flag before it on the command line.
                let value = line[i + "tip: to pass '".len()..].split('\'').next().unwrap_or("").to_string();
                let at = argv.iter().skip(2).position(|a| !value.is_empty() && a.starts_with(&value)).map(|k| k + 2);
                let flag = at.map(|k| (argv[k - 1].clone(), argv[k].clone()));
                line.truncate(i);
                line += &match flag.filter(|(f, _)| f.starts_with("--")) {
                    Some((f, v)) => format!("tip: give a value that starts with '-' after '=': {f}={v}"),
                    None => "tip: give a value that starts with '-' after '=', as in --normal=-1,0,0".to_string(),
                };
            }
            refuse(&scene.as_ref().map_or(line.clone(), |sc| sc.explain(&line)));
        }
    };
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    let quiet = cli.command.data().is_some_and(|d| d.quiet);
    let default_level = if quiet { "warn" } else { "info" };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("BRICKCAST_LOG").unwrap_or_else(|_| default_level.into()),
        )
        .with_writer(std::io::stderr)
        .without_time()
        .init();
    brickcast::output::plan::temps::install_signal_handlers();
    // Scaling studies read metrics files only: no MPI, no thread pool.
    if let Command::Scaling(a) = &cli.command {
        return scaling(a);
    }
    // Collective reads need MPI even for one process started without a
    // launcher (an MPI singleton).
    let collective = cli.command.data().is_some_and(|d| d.io == settings::IoMode::Collective);
    // Open MPI 4.1's own MPI-IO (OMPIO) returned wrong values in a
    // collective read of small Enzo grids at 3 ranks (docs/performance.md);
    // ROMIO, the two-phase implementation the big sites run, is right.
    // Choose it unless the user chose.
    if collective && std::env::var_os("OMPI_MCA_io").is_none() {
        std::env::set_var("OMPI_MCA_io", "romio321");
    }
    let comm: Box<dyn Comm> = if MpiComm::launched_by_mpi() || collective {
        match MpiComm::init() {
            Ok(c) => Box::new(c),
            Err(e) => {
                eprintln!("error: {e}");
                std::process::exit(2);
            }
        }
    } else {
        Box::new(SingleComm)
    };
    // Every log line of the main thread names its rank (`rank{r=N}:`).
    let _rank_span = tracing::info_span!("rank", r = comm.rank()).entered();
    if lists_colormaps(&cli.command) {
        if comm.rank() == 0 {
            print!("{}", brickcast::transfer::colormap::listing());
        }
        return;
    }
    // --dump-scene: the settings as a scene file, before anything else,
    // written by rank 0 (every rank checks the settings alike).
    // The dump keeps the scene file's outputs that this run leaves out.
    let dump_matches = if dump_argv != argv { command().try_get_matches_from(&dump_argv).ok() } else { None };
    if let Some((name, sub)) = dump_matches.as_ref().unwrap_or(&matches).subcommand() {
        let (dump, keyframes) = match &cli.command {
            Command::Render(a) => (a.dump_scene.clone(), Vec::new()),
            Command::Movie(a) => {
                (a.render.dump_scene.clone(), scene.as_ref().map(|s| s.keyframes.clone()).unwrap_or_default())
            }
            _ => (None, Vec::new()),
        };
        if let Some(path) = dump {
            // The settings must be valid before they are written.
            let checked = match &cli.command {
                Command::Render(a) => a.settings().map(|s| s.data),
                Command::Movie(a) => a.settings().map(|s| s.0.data),
                _ => unreachable!(),
            };
            let data = match checked {
                Ok(d) => d,
                Err(e) => {
                    let line = scene.as_ref().map_or(e.to_string(), |sc| sc.explain(&e.to_string()));
                    fail(comm.as_ref(), &format!("error: {line}"), USAGE);
                }
            };
            let mut inputs: Vec<std::path::PathBuf> = data.scene_file.iter().cloned().collect();
            if data.dataset != "demo" {
                inputs.push(brickcast::data::split_spec(&data.dataset).0.into());
            }
            let cmd = command();
            let text = scene_file::dump(sub, cmd.find_subcommand(name).expect("subcommand"), &keyframes);
            if comm.rank() == 0 {
                if let Err(e) = scene_file::write_scene(&path, &text, &inputs) {
                    fail(comm.as_ref(), &format!("error: {e}"), 1);
                }
            }
            comm.barrier().unwrap_or_else(|e| fail(comm.as_ref(), &format!("error: {e}"), 1));
            if !quiet && comm.rank() == 0 {
                eprintln!("wrote scene {}", path.display());
            }
        }
    }
    // The settings as a scene file, for the outputs' metadata.
    let scene_text: Option<String> = match (&cli.command, matches.subcommand()) {
        (Command::Render(_) | Command::Movie(_) | Command::Project(_), Some((name, sub))) => {
            let cmd = command();
            let keyframes = scene.as_ref().map(|s| s.keyframes.clone()).unwrap_or_default();
            cmd.find_subcommand(name).map(|c| scene_file::dump(sub, c, &keyframes))
        }
        _ => None,
    };
    if let Err(e) = run(&cli, comm.as_ref(), scene.as_ref(), scene_text) {
        // One line, in one write so ranks' lines do not interleave, then
        // this rank's partial outputs go (before the abort). The line comes
        // first: removing a temporary file that other ranks are writing
        // makes their writes fail, and their errors must not be the only
        // ones the job prints.
        let chain: Vec<String> =
            e.chain().map(|c| c.to_string()).map(|m| scene.as_ref().map_or(m.clone(), |s| s.explain(&m))).collect();
        let current = brickcast::fault::current();
        // The launcher's SIGTERM that follows an abort needs no second line.
        brickcast::output::plan::temps::mark_failing();
        if comm.size() > 1 && comm.rank() != 0 && matches!(current.as_str(), "" | "open" | "metadata") {
            // An error in the settings or the metadata is every rank's: let
            // rank 0 report it once and abort the job; speak up only if it
            // does not (a failure of this rank alone).
            std::thread::sleep(std::time::Duration::from_millis(2500));
        }
        let phase = if current.is_empty() { String::new() } else { format!(" (phase {current})") };
        let line = if comm.size() > 1 {
            format!("error on rank {} of {}{phase}: {}\n", comm.rank(), comm.size(), chain.join(": "))
        } else {
            format!("error{phase}: {}\n", chain.join(": "))
        };
        use std::io::Write;
        let _ = std::io::stderr().lock().write_all(line.as_bytes());
        brickcast::output::plan::temps::remove_all();
        let code = if e.downcast_ref::<Usage>().is_some() { USAGE } else { 1 };
        if comm.size() > 1 {
            comm.abort(code);
        }
        std::process::exit(code);
    }
}
