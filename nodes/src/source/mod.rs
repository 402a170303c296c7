//! Source kinds: data from outside the cache.

mod files;

pub use files::Files;
