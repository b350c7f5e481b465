//! How the kernels are shaped for the device they run on.
//!
//! A GPU hides memory latency with many invocations in flight: the octave kernel runs 256 per
//! workgroup and the 3x3 sums walk four reference points per step. A CPU adapter (lavapipe,
//! SwiftShader) runs a workgroup as a loop over its SIMD vectors, keeps a loop's carried values
//! in memory and loads per lane: fewer invocations doing more each, and more points per step,
//! cost less there. Where the device has subgroup operations, the sums' per-mask totals are added
//! with them. A mask table of several chunks (5x5) is summed on a GPU by one shared-tile kernel
//! that loads each band value once for all chunks; on a CPU adapter, where a load is a cached
//! memory read, by one pipeline per chunk (the copy cost 7–13% of the sums' time on lavapipe).
//! The features are the same either way (the octave kernel's values are bit-identical; the sums
//! are added in another order, within SPEC §3's tolerance).

/// The kernel shapes of one device context.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tuning {
    /// Invocations per octave-kernel workgroup: 64, 128 or 256 (`shaders/octave.wgsl`'s `NI`:
    /// at least the widest stage's 48 lines, whole shares of a tile's 1024 outputs, at most 16
    /// each, within every device's 256).
    pub octave_invocations: u32,
    /// Reference points per step of the 3x3 sums walk (1 to 8; 5x5 takes two at most).
    pub sums_rows_3x3: u32,
    /// Add the sums' per-mask totals with subgroup operations where the device has them.
    pub subgroups: bool,
    /// Sum a table of several mask chunks in one workgroup from the band tile copied into
    /// workgroup memory (`shaders::autocorr_shared_tile`), not one pipeline per chunk.
    pub shared_tile_sums: bool,
}

impl Tuning {
    /// For GPUs.
    pub const GPU: Tuning = Tuning {
        octave_invocations: 256,
        sums_rows_3x3: 4,
        subgroups: true,
        shared_tile_sums: true,
    };
    /// For CPU adapters.
    pub const CPU_ADAPTER: Tuning = Tuning {
        octave_invocations: 64,
        sums_rows_3x3: 8,
        subgroups: true,
        shared_tile_sums: false,
    };

    /// Whether the kernels can take these shapes; the error says what they can.
    pub fn check(&self) -> crate::error::Result<()> {
        if ![64, 128, 256].contains(&self.octave_invocations) {
            return Err(crate::error::Error::Unsupported {
                what: format!("{} octave-kernel invocations", self.octave_invocations),
                why: "the octave kernel takes 64, 128 or 256".into(),
            });
        }
        if !(1..=8).contains(&self.sums_rows_3x3) {
            return Err(crate::error::Error::Unsupported {
                what: format!("{} sums points per step", self.sums_rows_3x3),
                why: "the sums walk takes 1 to 8".into(),
            });
        }
        Ok(())
    }

    /// The shapes for an adapter: `VCTX_GPU_TUNING=gpu|cpu` if set (to compare the two on one
    /// device; another value is an error), else [`Tuning::CPU_ADAPTER`] for a CPU adapter and
    /// [`Tuning::GPU`] otherwise.
    pub fn for_adapter(device_type: wgpu::DeviceType) -> crate::error::Result<Tuning> {
        match std::env::var("VCTX_GPU_TUNING") {
            Ok(v) if v == "gpu" => Ok(Tuning::GPU),
            Ok(v) if v == "cpu" => Ok(Tuning::CPU_ADAPTER),
            Ok(v) => Err(crate::error::Error::Unsupported {
                what: format!("VCTX_GPU_TUNING={v}"),
                why: "it takes gpu or cpu".into(),
            }),
            Err(_) if device_type == wgpu::DeviceType::Cpu => Ok(Tuning::CPU_ADAPTER),
            Err(_) => Ok(Tuning::GPU),
        }
    }

    /// Reference points per step of the sums walk for a window radius: a 5x5 window and the
    /// products of more than two points would not stay in a GPU's registers next to 40 sums.
    pub fn sums_rows(&self, radius: usize) -> i32 {
        let rows = self.sums_rows_3x3 as i32;
        if radius <= 1 {
            rows
        } else {
            rows.min(2)
        }
    }

    /// The name bench output reports.
    pub fn name(&self) -> &'static str {
        match *self {
            Tuning::GPU => "gpu",
            Tuning::CPU_ADAPTER => "cpu",
            _ => "custom",
        }
    }
}
