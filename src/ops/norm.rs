//! norm op family (to be written).

pub fn param_structs() -> Vec<super::ParamStruct> {
    Vec::new()
}
