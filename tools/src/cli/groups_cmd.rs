//! `sang groups`: frames in, groupings out (DESIGN.md's JSON-lines formats).

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::ahc_args::{flags_of, AhcArgs};
use super::eval_groups::Method;
use super::growl_args::GrowlArgs;
use super::ospace_args::{ospace_flags_of, OspaceArgs};
use crate::data::{self, AnnotatedFrame};
use crate::detect::{run_ahc, run_growl_with, run_ospace};

#[derive(Debug, Args)]
pub struct GroupsArgs {
    #[arg(long, value_enum, default_value_t = Method::Ahc)]
    pub method: Method,
    #[command(flatten)]
    pub ahc: AhcArgs,
    #[command(flatten)]
    pub growl: GrowlArgs,
    #[command(flatten)]
    pub ospace: OspaceArgs,
    /// Frames to group: a frames JSON-lines file or any dataset argument; `-` or absent reads
    /// JSON lines from standard input.
    #[arg(long)]
    pub input: Option<String>,
    /// Where the groups go (JSON lines); standard output when absent.
    #[arg(long)]
    pub output: Option<PathBuf>,
}

pub fn run(args: &GroupsArgs) -> anyhow::Result<()> {
    let frames = match args.input.as_deref() {
        None | Some("-") => data::jsonl::read_frames_from(std::io::stdin().lock(), "<stdin>")?,
        Some(spec) => data::load(spec)?.frames,
    };
    let refs: Vec<&AnnotatedFrame> = frames.iter().collect();
    let config = args.ahc.config();
    let run = match args.method {
        Method::Ahc => run_ahc(&config, &refs)?,
        Method::Ospace => run_ospace(&args.ospace.config(), &refs)?,
        Method::Growl | Method::Igrowl => {
            anyhow::ensure!(!args.growl.retrain, "--retrain belongs to `sang eval groups`");
            let model = args.growl.load(args.method == Method::Igrowl)?;
            run_growl_with(&model, args.growl.decoder, &refs)?
        }
    };
    let out: Box<dyn Write> = match &args.output {
        Some(p) => {
            Box::new(std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?)
        }
        None => Box::new(std::io::stdout().lock()),
    };
    let mut out = BufWriter::new(out);
    for (f, groups) in frames.iter().zip(&run.groups) {
        data::jsonl::write_grouping(&mut out, f.t, groups)?;
    }
    out.flush()?;
    eprintln!(
        "grouped {} frames with {} ({:.2} us/frame)",
        frames.len(),
        match args.method {
            Method::Ahc => format!("ahc {}", flags_of(&config)),
            Method::Ospace => format!("ospace {}", ospace_flags_of(&args.ospace.config())),
            m => format!("{} --decoder {}", m.name(), args.growl.decoder.name()),
        },
        run.us_per_frame
    );
    Ok(())
}
