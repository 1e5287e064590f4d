//! `shearwarp phantom`: writes a standard test volume.

use std::path::PathBuf;

use clap::Args;

use shearwarp::{save, Endian, Phantom, Result, SampleType, SaveOptions};

/// The options of `phantom`.
#[derive(Args)]
pub(super) struct PhantomArgs {
    /// marschner-lobb, shepp-logan, sphere or slab.
    pub(super) name: String,
    /// Edge length in voxels.
    #[arg(long, default_value_t = 64)]
    pub(super) size: usize,
    /// Sample type: u8, u16, i16, f32.
    #[arg(long = "type", default_value = "u8")]
    pub(super) sample_type: String,
    /// Output file (.nrrd, .nhdr, .mhd, .mha, .nii, .nii.gz, .den, .raw).
    #[arg(short, long)]
    pub(super) output: PathBuf,
    /// Compress the data (gzip for NRRD, zlib for MetaImage).
    #[arg(long)]
    pub(super) compress: bool,
}

/// Runs `phantom`.
pub(super) fn phantom(a: PhantomArgs) -> Result<()> {
    let p = Phantom::parse(&a.name)?;
    let t = SampleType::parse(&a.sample_type)?;
    let vol = p.volume(a.size, t)?;
    save(
        &vol,
        &a.output,
        SaveOptions {
            endian: Endian::Little,
            compress: a.compress,
        },
    )?;
    eprintln!("wrote {} ({}^3 {})", a.output.display(), a.size, t.name());
    Ok(())
}
