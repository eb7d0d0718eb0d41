//! `priormap convert IN OUT`: between cloud formats, by extension.

use std::path::PathBuf;

use anyhow::Result;
use priormap_formats::io::{read_cloud, write_cloud, ReadOptions};
use priormap_formats::LabelScheme;

/// Arguments of `priormap convert`.
#[derive(clap::Args)]
pub struct Args {
    /// The cloud to read (.pcd .ply .las .laz .bin).
    pub input: PathBuf,
    /// The cloud to write; its extension picks the format (.pcd .ply .las .laz .bin).
    pub output: PathBuf,
    /// The scheme the input's label field is written in.
    #[arg(long, value_parser = super::parse_scheme)]
    pub labels: Option<LabelScheme>,
    /// Store labels in the priormap taxonomy instead of the input's scheme.
    #[arg(long)]
    pub to_priormap_labels: bool,
    /// Skip points with NaN or infinite coordinates instead of failing.
    #[arg(long)]
    pub drop_non_finite: bool,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let mut cloud = read_cloud(
        &args.input,
        &ReadOptions {
            drop_non_finite: args.drop_non_finite,
        },
    )?;
    if let Some(s) = args.labels {
        cloud.set_label_scheme(s);
    }
    if args.to_priormap_labels {
        cloud.labels_to_priormap();
    }
    write_cloud(&args.output, &cloud)?;
    eprintln!(
        "wrote {} points ({}) to {}",
        cloud.len(),
        cloud.field_names().join(" "),
        args.output.display()
    );
    Ok(())
}
