//! `priormap`: build prior maps of street intersections and inspect them.

mod cmd;
mod glb;
mod memory;
mod progress;
mod scoring;
mod sim;

use clap::{Parser, Subcommand};

/// Prior maps of street intersections for assistive pedestrian navigation.
#[derive(Parser)]
#[command(name = "priormap", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Import the bundled sample intersection corner into a map and print its info.
    Demo(cmd::demo::Args),
    /// Describe a point-cloud file or a map: points, bounds, fields, classes, tiles.
    Info(cmd::info::Args),
    /// Convert a point cloud between formats (by extension: .pcd .ply .las .laz .bin).
    Convert(cmd::convert::Args),
    /// Import point clouds into a tiled, georeferenced map (format v1).
    Import(cmd::import::Args),
    /// Annotate a map from GeoJSON: check it, paint point labels, remake the bird's-eye rasters.
    Annotate(cmd::annotate::Args),
    /// Find road, sidewalk, curbs and crosswalks with no annotation: labels and proposals.
    Autolabel(cmd::autolabel::Args),
    /// Label a map's points from segmented camera images with known poses (depth-tested votes).
    TransferLabels(cmd::transfer_labels::Args),
    /// Export a map's annotations (GeoJSON), bird's-eye labels (PNG) or a 3-D model (glTF).
    Export(cmd::export::Args),
    /// Register one cloud to another (ICP, point-to-plane or GICP).
    Register(cmd::register::Args),
    /// Build a map from a hand-held LiDAR walk: odometry, loop closures, pose graph, tiles.
    Build(cmd::build::Args),
    /// Trajectory errors against ground truth (ATE, RPE, recall, safety), as evo computes them.
    Eval(cmd::eval::Args),
    /// Localize every frame of a session (MCAP file or stream): bird's-eye tracking, IMU, GPS.
    Localize(cmd::localize::Args),
    /// Localize one camera frame against a map by particle scoring.
    LocalizeFrame(cmd::localize_frame::Args),
    /// Measure speeds (reading each cloud format, particle scoring).
    Bench(cmd::bench::Args),
    /// Simulate an intersection, a LiDAR mapping walk, or a wearable session, with truth.
    #[command(subcommand)]
    Simulate(cmd::simulate::Command),
}

fn main() {
    quiet_decoder_panics();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Info(a) => cmd::info::run(a),
        Command::Convert(a) => cmd::convert::run(a),
        Command::Import(a) => cmd::import::run(a),
        Command::Annotate(a) => cmd::annotate::run(a),
        Command::Autolabel(a) => cmd::autolabel::run(a),
        Command::TransferLabels(a) => cmd::transfer_labels::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::Register(a) => cmd::register::run(a),
        Command::Build(a) => cmd::build::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Localize(a) => cmd::localize::run(a),
        Command::LocalizeFrame(a) => cmd::localize_frame::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Simulate(c) => cmd::simulate::run(c),
    };
    if let Err(e) = result {
        // Errors are reported once, here.
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

/// The LAS/LAZ reader turns panics of the LAZ decoder into errors that name the file; keep
/// their raw panic messages off the terminal. Every other panic is reported as usual.
fn quiet_decoder_panics() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let in_decoder = info
            .location()
            .is_some_and(|l| l.file().contains("/laz-") || l.file().contains("/las-"));
        if !in_decoder {
            default(info);
        }
    }));
}
