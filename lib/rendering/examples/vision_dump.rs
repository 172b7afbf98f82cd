use activetouch_objects::{ProceduralSettings, generate_object};
use activetouch_rendering::renderer::DepthRenderer;
use activetouch_rendering::vision::VisionSetup;
fn main() {
    let r = DepthRenderer::new(true);
    let setup = VisionSetup::default();
    for i in 0..4u64 {
        let o = generate_object(7, i, &ProceduralSettings::default()).unwrap();
        let img = r.vision(&o.mesh, &setup, [0.8, 0.4, 0.2]);
        let mut out = format!("P6\n{} {}\n255\n", img.width, img.height).into_bytes();
        out.extend_from_slice(&img.rgb);
        std::fs::write(format!("/tmp/vision_{i}.ppm"), out).unwrap();
    }
}
