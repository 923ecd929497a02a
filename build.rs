//! Build script. (The C header of the payload layouts will be generated here.)

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
}
