//! Examples of secest used as a library; the programs are `examples/*.rs`
//! (`cargo run --release -p secest-examples --example custom_sink`). This library is empty:
//! it exists so that the examples have a package to belong to.
