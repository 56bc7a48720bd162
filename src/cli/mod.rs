//! Command-line interface: raw arguments are parsed once (clap) and turned
//! into validated pipeline settings; nothing else reads the arguments.
//!
//! The top-level [`Cli`] and its [`Command`]s live here. Each command's
//! arguments and their conversion into the library's settings are in a
//! file of their own (`render`, `movie`, `project`, `tf`, `info`,
//! `scaling`); the argument groups several commands flatten in are in
//! `data` (the dataset and how it is read), `camera` (the view) and
//! `groups` (transfer function, sampling, tiles, image outputs, scene
//! files); `values` makes the domain enums clap values and `parse` reads
//! numbers and vectors from flag text. [`scene_file`] reads and writes TOML
//! scene files, whose keys are these flags. This module tree and `main.rs`
//! are the only users of `clap`.

mod camera;
mod data;
mod groups;
mod info;
mod movie;
mod parse;
mod project;
mod render;
mod scaling;
pub mod scene_file;
mod tf;
mod values;

pub use camera::CameraArgs;
pub use data::DataArgs;
pub use groups::{
    check_samples_per_cell, check_tile_size, ImageOutputArgs, SamplingArgs, SceneArgs, TfFlags, TileArgs,
};
pub use info::InfoArgs;
pub use movie::MovieArgs;
pub use project::ProjectArgs;
pub use render::RenderArgs;
pub use scaling::{ScalingAction, ScalingArgs, ScalingPredictArgs, ScalingReportArgs};
pub use tf::TfArgs;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "brickcast", version, about = "MPI-first volume renderer for AMR simulation data")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Volume-render a field (emission/absorption through a transfer function).
    Render(RenderArgs),
    /// Render the frames of a camera motion from one build of the bricks
    /// (-o DIR/frame_%04d.png), and an MP4 with ffmpeg.
    Movie(MovieArgs),
    /// Off-axis projection: the line integral of a field (optionally weighted).
    Project(ProjectArgs),
    /// Describe a dataset: levels, grids, cells, fields, domain, extrema.
    Info(InfoArgs),
    /// Transfer-function helper: the finest data's extrema and histogram,
    /// recommended bounds, and a plot of the transfer function over it.
    Tf(TfArgs),
    /// Scaling studies from --metrics records: `report` (CSV, plots and a
    /// summary of the runs) and `predict` (a cost model calibrated on the
    /// runs, extrapolated to other rank counts and images; docs/tuning.md).
    Scaling(ScalingArgs),
}

/// The CLI's command definition as `brickcast` parses its arguments:
/// every option that takes a value takes a negative number after a space
/// too (`--width -1` reaches the range check, which names it), and a flag
/// given again overrides itself, so that the flags beside `--scene` (which
/// follow the file's) override the file's.
pub fn command() -> clap::Command {
    use clap::CommandFactory;
    let negatives = |c: clap::Command| {
        c.mut_args(|a| {
            if a.get_long().is_some()
                && a.get_num_args().is_none_or(|n| n.takes_values())
                && !matches!(
                    a.get_action(),
                    clap::ArgAction::SetTrue | clap::ArgAction::Help | clap::ArgAction::Version
                )
            {
                a.allow_negative_numbers(true)
            } else {
                a
            }
        })
    };
    Cli::command()
        .mut_subcommands(negatives)
        .mut_subcommand("render", |c| c.args_override_self(true))
        .mut_subcommand("movie", |c| c.args_override_self(true))
        .mut_subcommand("project", |c| c.args_override_self(true))
}

/// A clap error as one line: the error and clap's tip, without the usage
/// block (what `brickcast` prints for a usage error).
pub fn one_line(e: &clap::Error) -> String {
    let text = e.render().to_string();
    let parts: Vec<&str> = text
        .lines()
        .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    parts.join(" ")
}

/// What [`parse_settings`] makes of a `render` or `movie` command line.
pub struct Parsed {
    pub settings: crate::settings::RenderSettings,
    /// A movie's (`None` for `render`).
    pub movie: Option<crate::settings::MovieSettings>,
    pub matches: clap::ArgMatches,
    pub scene: Option<scene_file::SceneFile>,
}

/// Parse `argv` (`brickcast render|movie ...`, `--scene FILE` expanded) as
/// `brickcast` does, into checked settings; a usage error is one line, as
/// the CLI prints it (the Python module's scene files).
pub fn parse_settings(argv: Vec<String>) -> crate::Result<Parsed> {
    use clap::FromArgMatches;
    let scene_file::Expanded { argv, scene, .. } = scene_file::expand(argv, &command())?;
    let explain = |m: String| scene.as_ref().map_or(m.clone(), |sc| sc.explain(&m));
    let matches = command()
        .try_get_matches_from(&argv)
        .map_err(|e| crate::Error::invalid(explain(one_line(&e).trim_start_matches("error: ").to_string())))?;
    let cli = Cli::from_arg_matches(&matches).map_err(|e| crate::Error::invalid(e.to_string()))?;
    let (settings, movie) = match &cli.command {
        Command::Render(a) => (a.settings(), None),
        Command::Movie(a) => match a.settings() {
            Ok((s, m)) => (Ok(s), Some(m)),
            Err(e) => (Err(e), None),
        },
        _ => return Err(crate::Error::invalid("parse_settings: a render or movie command line")),
    };
    let mut settings = settings.map_err(|e| match e {
        crate::Error::Invalid(m) => crate::Error::invalid(explain(m)),
        other => other,
    })?;
    let mut movie = movie;
    if let Some(sc) = &scene {
        if let Some(m) = movie.as_mut() {
            if m.keyframes.is_empty() {
                m.keyframes = sc.keyframes.clone();
            }
        }
        settings.data.scene_file.get_or_insert_with(|| sc.path.clone());
    }
    Ok(Parsed { settings, movie, matches, scene })
}

impl Command {
    /// The dataset group of a command that reads data: `None` for `info`
    /// (a dataset name only) and `scaling` (metrics files).
    pub fn data(&self) -> Option<&DataArgs> {
        match self {
            Command::Render(a) => Some(&a.data),
            Command::Movie(a) => Some(&a.render.data),
            Command::Project(a) => Some(&a.data),
            Command::Tf(a) => Some(&a.data),
            Command::Info(_) | Command::Scaling(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::budget::{MAX_IMAGE_SIDE, MAX_SAMPLES_PER_CELL};
    use crate::camera::LensKind;
    use crate::composite::Strategy;
    use crate::raycast::PathUnit;
    use crate::settings::{IoMode, StereoMode};
    use clap::CommandFactory;

    fn parse(args: &[&str]) -> std::result::Result<Cli, clap::Error> {
        Cli::try_parse_from([&["brickcast"][..], args].concat())
    }

    /// The settings error of a command line that parses.
    fn refused(args: &[&str]) -> String {
        let e = match parse(args).unwrap().command {
            Command::Render(a) => a.settings().map(|_| ()),
            Command::Movie(a) => a.settings().map(|_| ()),
            Command::Project(a) => a.settings().map(|_| ()),
            Command::Tf(a) => a.settings().map(|_| ()),
            _ => Ok(()),
        };
        e.err().map(|e| e.to_string()).unwrap_or_default()
    }

    #[test]
    fn every_command_checks_its_tile_size_and_samples() {
        let o = ["-o", "f_%03d.png"];
        for cmd in ["render", "movie", "project"] {
            let at = |flag: &str, v: &str, extra: &[&str]| refused(&[&[cmd, "demo", flag, v][..], &o, extra].concat());
            assert!(at("--tile-size", "0", &[]).contains("--tile-size 0: must be from 1"), "{cmd}");
            assert_eq!(at("--tile-size", &MAX_IMAGE_SIDE.to_string(), &[]), "", "{cmd}");
            let interpolate: &[&str] = if cmd == "project" { &["--interpolate"] } else { &[] };
            assert!(
                at("--samples-per-cell", "0", interpolate).contains("--samples-per-cell 0: must be from 1"),
                "{cmd}"
            );
            let most = MAX_SAMPLES_PER_CELL.to_string();
            assert_eq!(at("--samples-per-cell", &most, interpolate), "", "{cmd}");
        }
        // Projections without --interpolate take no samples.
        assert_eq!(refused(&["project", "demo", "--samples-per-cell", "0"]), "");
    }

    #[test]
    fn lenses_and_other_domain_values_parse_from_their_names() {
        for k in LensKind::ALL {
            let Command::Render(a) = parse(&["render", "demo", "--lens", k.name()]).unwrap().command else { panic!() };
            assert_eq!(a.camera.settings().unwrap().lens, k);
        }
        let Command::Render(a) = parse(&["render", "demo"]).unwrap().command else { panic!() };
        assert_eq!(
            (a.camera.lens, a.path_unit, a.composite, a.stereo),
            (LensKind::PlaneParallel, PathUnit::Code, Strategy::BinarySwap, None)
        );
        assert_eq!(a.data.io, IoMode::Independent);
        let args = [
            "render",
            "demo",
            "--path-unit",
            "depth",
            "--composite",
            "tree",
            "--stereo",
            "side-by-side",
            "--io",
            "collective",
        ];
        let Command::Render(a) = parse(&args).unwrap().command else { panic!() };
        assert_eq!(
            (a.path_unit, a.composite, a.stereo),
            (PathUnit::Depth, Strategy::Tree, Some(StereoMode::SideBySide))
        );
        assert_eq!(a.data.io, IoMode::Collective);
        // The lens's own fov range, before any data is read.
        assert_eq!(
            refused(&["render", "demo", "--lens", "fisheye", "--fov", "361"]),
            "invalid setting: --fov 361: a fisheye fov must lie in (0, 360] degrees"
        );
        assert_eq!(refused(&["render", "demo", "--lens", "spherical", "--fov", "400"]), "");
    }

    #[test]
    fn a_bad_io_mode_is_refused_with_the_settings_message() {
        let e = parse(&["tf", "demo", "--io", "bogus"]).unwrap_err();
        assert_eq!(e.kind(), clap::error::ErrorKind::InvalidValue);
        let text = e.render().to_string();
        assert_eq!(
            text.lines().next().unwrap(),
            "error: invalid setting: --io 'bogus': expected independent or collective"
        );
    }

    #[test]
    fn shared_flags_keep_each_command_s_help() {
        let cli = Cli::command();
        let help = |cmd: &str, id: &str| {
            let sub = cli.find_subcommand(cmd).unwrap();
            let arg = sub.get_arguments().find(|a| a.get_id() == id).unwrap_or_else(|| panic!("{cmd} --{id}"));
            arg.get_help().map(|h| h.to_string()).unwrap_or_default()
        };
        assert_eq!(
            help("render", "tile_size"),
            "Images larger than N x N pixels are rendered, composited and written in N x N tiles"
        );
        assert_eq!(help("movie", "tile_size"), help("render", "tile_size"));
        assert_eq!(
            help("project", "tile_size"),
            "Images larger than TILE^2 pixels are projected tile by tile and never held whole"
        );
        assert_eq!(help("render", "samples_per_cell"), "Samples per cell crossing");
        assert_eq!(help("project", "samples_per_cell"), "Samples per cell crossing with --interpolate");
        assert_eq!(help("render", "raw"), "Raw float32 [H][W][4] RGBA .npy");
        assert_eq!(help("project", "raw"), "Raw float32 [H][W] .npy");
        assert_eq!(help("project", "output"), "Output PNG (log colormap)");
        assert!(help("project", "scene")
            .starts_with("Read the settings from a TOML scene file ([data], [camera], [project]"));
        assert!(help("project", "no_scene_outputs")
            .ends_with("(-o, --raw, --fits, ...): only those named on the command line"));
        assert_eq!(help("render", "log"), "Render log10 of the field (default when the field is positive)");
        assert_eq!(help("tf", "log"), "log10 scaling (default: when the field is positive over two decades or more)");
        assert_eq!(help("tf", "linear"), "");
        assert_eq!(help("tf", "tf"), "The transfer function to plot (the render's --tf syntax)");
        assert_eq!(help("tf", "bounds"), "Histogram and transfer-function bounds LO,HI (in log10 with --log)");
    }
}
