//! Shader validation with naga (no GPU needed): every WGSL file and every specialised sums
//! kernel parses and validates, and the uniform structs match their Rust twins byte for byte.

use super::{shaders, uniforms};
use crate::config::{FeatureConfig, Grid, Intensity};

#[test]
fn every_shader_validates_with_naga_and_matches_its_rust_twins() {
    let mut seen = Vec::new();
    for (name, src, entries) in shaders::SHADERS {
        let module = shaders::validate(name, src).unwrap_or_else(|e| panic!("{e}"));
        for e in *entries {
            let ep = module
                .entry_points
                .iter()
                .find(|p| p.name == *e)
                .unwrap_or_else(|| panic!("{name}: no entry point {e}"));
            assert_eq!(ep.stage, naga::ShaderStage::Compute, "{name}: {e}");
        }
        assert_eq!(
            module.entry_points.len(),
            entries.len(),
            "{name}: entry points"
        );
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        for (handle, ty) in module.types.iter() {
            let Some(tname) = ty.name.as_deref() else {
                continue;
            };
            if let Some((_, size)) = uniforms::TWINS.iter().find(|(n, _)| *n == tname) {
                assert_eq!(
                    layouter[handle].size as usize, *size,
                    "{name}: struct {tname} is {} bytes in WGSL, {size} in Rust",
                    layouter[handle].size
                );
                seen.push(tname.to_string());
            }
        }
    }
    seen.sort();
    assert_eq!(seen, ["Band", "OctaveOp", "Params", "PlaneOp", "Tile"]);
    // The constants the host relies on.
    for (c, v) in [("CHUNK", uniforms::CHUNK), ("WG", uniforms::WG)] {
        assert!(
            shaders::AUTOCORR.contains(&format!("const {c}: u32 = {v}u;")),
            "autocorr.wgsl {c} != {v}"
        );
    }
    // The sums kernel specialised for every mask table a configuration can give.
    for grid in [Grid::G3x3, Grid::G5x5] {
        for orders in [
            vec![0, 1, 2],
            vec![0],
            vec![1],
            vec![2],
            vec![0, 2],
            vec![1, 2],
        ] {
            for intensity in [Intensity::None, Intensity::Rms] {
                let cfg = FeatureConfig {
                    grid,
                    orders: orders.clone(),
                    intensity,
                    ..FeatureConfig::thesis()
                };
                let rows = super::plan::mask_rows(&cfg);
                for shape in [super::Tuning::GPU, super::Tuning::CPU_ADAPTER] {
                    let steps = shape.sums_rows(grid.radius());
                    let src = shaders::autocorr_for(&rows, grid.radius(), steps, false);
                    let name = format!("autocorr.wgsl for {grid:?} {orders:?} {intensity:?}");
                    let module = shaders::validate(&name, &src).unwrap_or_else(|e| panic!("{e}"));
                    assert!(module.entry_points.iter().any(|e| e.name == "tile_sums"));
                    // Straight-line code: one accumulation per mask, no table reads.
                    assert_eq!(src.matches("(*acc)[").count(), rows.len(), "{name}");
                    assert!(!src.contains("masks[m0 + m]"), "{name}");
                    // `steps` window rows loaded per step of the walk, 2r rows before it.
                    let r = grid.radius() as i32;
                    let loads = (2 * r + steps) * (2 * r + 1);
                    let found = src.matches("band_value(bd, frame, y + ").count() as i32;
                    assert_eq!(found, loads, "{name}");
                    // The subgroup reduction: valid where the device has subgroup operations,
                    // not where it has none.
                    let src = shaders::autocorr_for(&rows, grid.radius(), steps, true);
                    assert!(src.contains("subgroupAdd(acc[m])"), "{name}");
                    let caps = naga::valid::Capabilities::SUBGROUP;
                    shaders::validate_with(&name, &src, caps).unwrap_or_else(|e| panic!("{e}"));
                    assert!(shaders::validate(&name, &src).is_err(), "{name}");
                    // Several chunks (5x5): the shared-tile kernel reads the band once, in the
                    // staging loop, and walks the copied tile once per chunk.
                    let chunks = rows.len().div_ceil(super::uniforms::CHUNK as usize);
                    if chunks > 1 {
                        let src = shaders::autocorr_shared_tile(&rows, grid.radius(), steps, false);
                        let name = format!("shared-tile {name}");
                        shaders::validate(&name, &src).unwrap_or_else(|e| panic!("{e}"));
                        assert_eq!(src.matches("band_value(bd, frame, y").count(), 0, "{name}");
                        assert_eq!(src.matches("band_value(bd, frame, by, bx").count(), 1);
                        let reads = src.matches("tile_value(y + ").count() as i32;
                        assert_eq!(
                            reads,
                            2 * r * (2 * r + 1) + chunks as i32 * steps * (2 * r + 1)
                        );
                        assert_eq!(src.matches("(*acc)[").count(), rows.len(), "{name}");
                        assert_eq!(src.matches("walk_").count(), 2 * chunks, "{name}");
                        // Its workgroup memory fits what the engine asks of a device.
                        let (sw, sh) = shaders::shared_tile_size(grid.radius(), steps);
                        assert!((sw * sh + 2624) * 4 <= 7376 * 4, "{name}");
                        let src = shaders::autocorr_shared_tile(&rows, grid.radius(), steps, true);
                        let caps = naga::valid::Capabilities::SUBGROUP;
                        shaders::validate_with(&name, &src, caps).unwrap_or_else(|e| panic!("{e}"));
                    }
                }
            }
        }
    }
    // A broken shader is an error naming its file.
    let e = shaders::validate("broken.wgsl", "fn f() -> u32 { return 1.5; }").unwrap_err();
    assert!(e.contains("broken.wgsl"), "{e}");
}

/// A device error inside `scoped` (here a buffer both mapped for reading and for writing,
/// which WebGPU forbids) comes back as an error naming the work, not as the device handler's
/// panic; work without errors gives its value.
#[test]
fn device_errors_inside_a_scope_are_errors() {
    let ctx = match super::GpuContext::new() {
        Ok(ctx) => ctx,
        Err(e) if std::env::var_os("VCTX_REQUIRE_GPU").is_some() => panic!("{e}"),
        Err(_) => return,
    };
    let bad = ctx.scoped("making a test buffer", || {
        ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: 16,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::MAP_WRITE,
            mapped_at_creation: false,
        })
    });
    let e = bad.expect_err("an invalid buffer is an error").to_string();
    assert!(e.contains("making a test buffer"), "{e}");
    let good = ctx.scoped("making a test buffer", || 7);
    assert_eq!(good.unwrap(), 7);
}
