//! Every WGSL file parses and validates with naga (no adapter needed), and
//! every Rust parameter struct has its WGSL struct's size.

use geoaware::shaders::{wgsl_struct_size, ALL};

#[test]
fn every_shader_parses_and_validates() {
    let mut failures = Vec::new();
    for s in ALL {
        let module = match naga::front::wgsl::parse_str(s.source) {
            Ok(m) => m,
            Err(e) => {
                failures.push(format!("{}: {}", s.name, e.emit_to_string(s.source)));
                continue;
            }
        };
        // Plain shaders must validate with no capabilities at all (they run
        // on every adapter); subgroup twins with subgroup operations only.
        let caps =
            if s.needs_subgroups() { naga::valid::Capabilities::SUBGROUP } else { naga::valid::Capabilities::empty() };
        let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps);
        v.subgroup_stages(naga::valid::ShaderStages::COMPUTE)
            .subgroup_operations(naga::valid::SubgroupOperationSet::all());
        if let Err(e) = v.validate(&module) {
            failures.push(format!("{}: {}", s.name, e.emit_to_string(s.source)));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn param_structs_match_wgsl_sizes() {
    let structs = geoaware::ops::param_structs();
    assert!(!structs.is_empty());
    for p in structs {
        let size = wgsl_struct_size(p.shader, p.wgsl_name)
            .unwrap_or_else(|| panic!("struct {} not found in {}", p.wgsl_name, p.shader.name));
        assert_eq!(
            size as usize, p.rust_size,
            "{} in {}: WGSL {} bytes, Rust {}",
            p.wgsl_name, p.shader.name, size, p.rust_size
        );
        assert_eq!(p.rust_size % 16, 0, "{} must be a multiple of 16 bytes (uniform layout)", p.wgsl_name);
    }
}
