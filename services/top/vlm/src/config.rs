//! `config/vlm.toml`: the schema lives with the rest of the top layer's settings in crate `rt-top-config`
//! (services/top/config); re-exported here so the backends name it where they use it.

pub use rt_top_config::vlm::*;
