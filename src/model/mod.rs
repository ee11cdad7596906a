//! The networks of the paper (SPEC section 1). [`nvs`]: the novel-view-synthesis
//! network of stage one.

pub mod nvs;
