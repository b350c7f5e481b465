//! The WGSL sources (from `shaders/`) and their entry points.

/// `shaders/pyramid.wgsl`.
pub const PYRAMID: &str = include_str!("../../shaders/pyramid.wgsl");
/// `shaders/autocorr.wgsl`.
pub const AUTOCORR: &str = include_str!("../../shaders/autocorr.wgsl");

/// Every shader: (file name, source, compute entry points).
pub const SHADERS: &[(&str, &str, &[&str])] = &[
    ("pyramid.wgsl", PYRAMID, &["blur", "decimate", "pyr_up"]),
    (
        "autocorr.wgsl",
        AUTOCORR,
        &["tile_sums", "reduce_bands", "tile_means", "reduce_means"],
    ),
];

/// Parses and validates a shader with naga (no GPU needed); the error names the file.
pub fn validate(name: &str, source: &str) -> Result<naga::Module, String> {
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| format!("{name}: {}", e.emit_to_string(source)))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .map_err(|e| format!("{name}: {}", e.emit_to_string(source)))?;
    Ok(module)
}
