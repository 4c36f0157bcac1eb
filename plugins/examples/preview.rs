fn main() {
    let a = arch3d_plugins::sim::arch::generate(&arch3d_plugins::sim::arch::ArchParams::new(arch3d_plugins::sim::arch::Jaw::Lower, 1));
    a.mesh.write_ply(std::path::Path::new("/tmp/arch.ply")).unwrap();
    println!("{} tris", a.mesh.triangles.len());
}
