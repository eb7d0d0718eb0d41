//! One module per subcommand: parse, call the libraries, print.

pub mod annotate;
pub mod autolabel;
pub mod bench;
pub mod bench_bev;
pub mod bench_particles;
pub mod build;
pub mod convert;
pub mod demo;
pub mod eval;
pub mod export;
pub mod import;
pub mod info;
pub mod localize;
pub mod localize_frame;
pub mod localize_mcap;
pub mod register;
pub mod simulate;
pub mod transfer_labels;

use priormap_formats::LabelScheme;

/// Parses a `--labels` value.
pub fn parse_scheme(text: &str) -> Result<LabelScheme, String> {
    LabelScheme::from_name(text).ok_or_else(|| {
        let names: Vec<&str> = LabelScheme::ALL.iter().map(|s| s.name()).collect();
        format!(
            "unknown label scheme {text:?}; expected one of {}",
            names.join(", ")
        )
    })
}
