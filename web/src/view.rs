//! The live 3D view: the cloud as WebGL2 points, the MRP as a sphere of points, the
//! predicted target as an arrow, and an orbit camera (drag to orbit, shift-drag or right-drag
//! to pan, wheel to zoom).

use saner_shared::wire::messages::CloudFrame;
use wasm_bindgen::JsCast;
use web_sys::{
    HtmlCanvasElement, WebGl2RenderingContext as Gl, WebGlBuffer, WebGlProgram, WebGlUniformLocation,
    WebGlVertexArrayObject,
};

const VERTEX: &str = r"#version 300 es
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 colour;
uniform mat4 view_projection;
uniform float point_size;
out vec3 v_colour;
void main() {
  gl_Position = view_projection * vec4(position, 1.0);
  // Nearer points are drawn larger, so the cloud reads as surfaces.
  gl_PointSize = clamp(point_size / gl_Position.w, 1.0, 12.0);
  v_colour = colour;
}";

const FRAGMENT: &str = r"#version 300 es
precision mediump float;
in vec3 v_colour;
out vec4 colour;
void main() {
  vec2 c = gl_PointCoord * 2.0 - 1.0;
  if (dot(c, c) > 1.0) discard;
  colour = vec4(v_colour, 1.0);
}";

/// The orbit camera, around a target point in the robot's base frame (z up).
#[derive(Debug, Clone, Copy)]
pub struct Orbit {
    pub target: [f32; 3],
    pub yaw: f32,
    pub pitch: f32,
    pub distance: f32,
}

impl Default for Orbit {
    fn default() -> Self {
        // Behind and above the robot, looking out along +x where the camera looks.
        Self {
            target: [0.8, 0.0, 0.7],
            yaw: std::f32::consts::PI,
            pitch: 0.5,
            distance: 2.5,
        }
    }
}

type Mat4 = [f32; 16];

fn mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut out = [0.0; 16];
    for c in 0..4 {
        for r in 0..4 {
            out[c * 4 + r] = (0..4).map(|k| a[k * 4 + r] * b[c * 4 + k]).sum();
        }
    }
    out
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalise(a: [f32; 3]) -> [f32; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt().max(1e-9);
    [a[0] / n, a[1] / n, a[2] / n]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Orbit {
    pub fn eye(&self) -> [f32; 3] {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        [
            self.target[0] + self.distance * cp * cy,
            self.target[1] + self.distance * cp * sy,
            self.target[2] + self.distance * sp,
        ]
    }

    /// Column-major view-projection for a viewport of `aspect` (width / height).
    pub fn matrix(&self, aspect: f32) -> Mat4 {
        let eye = self.eye();
        let f = normalise(sub(self.target, eye));
        let s = normalise(cross(f, [0.0, 0.0, 1.0]));
        let u = cross(s, f);
        let view = [
            s[0],
            u[0],
            -f[0],
            0.0,
            s[1],
            u[1],
            -f[1],
            0.0,
            s[2],
            u[2],
            -f[2],
            0.0,
            -dot(s, eye),
            -dot(u, eye),
            dot(f, eye),
            1.0,
        ];
        let (near, far) = (0.02, 50.0);
        let t = 1.0 / (0.5f32 * 0.9).tan();
        let projection = [
            t / aspect,
            0.0,
            0.0,
            0.0,
            0.0,
            t,
            0.0,
            0.0,
            0.0,
            0.0,
            (far + near) / (near - far),
            -1.0,
            0.0,
            0.0,
            2.0 * far * near / (near - far),
            0.0,
        ];
        mul(&projection, &view)
    }

    pub fn rotate(&mut self, dx: f32, dy: f32) {
        self.yaw -= dx * 0.01;
        self.pitch = (self.pitch + dy * 0.01).clamp(-1.5, 1.5);
    }

    pub fn pan(&mut self, dx: f32, dy: f32) {
        let eye = self.eye();
        let f = normalise(sub(self.target, eye));
        let s = normalise(cross(f, [0.0, 0.0, 1.0]));
        let u = cross(s, f);
        let k = self.distance * 0.0015;
        for a in 0..3 {
            self.target[a] += (-s[a] * dx + u[a] * dy) * k;
        }
    }

    pub fn zoom(&mut self, wheel: f32) {
        self.distance = (self.distance * (1.0 + wheel * 0.001)).clamp(0.1, 20.0);
    }
}

/// Points added for the MRP (a sphere) and the target (an arrow), in a colour of their own.
pub fn markers(frame: &CloudFrame) -> (Vec<f32>, Vec<u8>) {
    let mut p = Vec::new();
    let mut c = Vec::new();
    if let Some(m) = frame.mrp {
        // A 3 cm sphere of points, golden-spiral spaced.
        let n = 400;
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let a = i as f32 * 2.399_963;
            p.extend_from_slice(&[
                m[0] + 0.03 * r * a.cos(),
                m[1] + 0.03 * r * a.sin(),
                m[2] + 0.03 * z,
            ]);
            c.extend_from_slice(&[0, 255, 120]);
        }
    }
    if let Some(t) = frame.target {
        // An arrow 15 cm long ending at the target, along the approach axis.
        let d = normalise(t.direction);
        for i in 0..150 {
            let s = i as f32 / 150.0 * 0.15;
            p.extend_from_slice(&[
                t.position[0] - d[0] * s,
                t.position[1] - d[1] * s,
                t.position[2] - d[2] * s,
            ]);
            c.extend_from_slice(&[255, 40, 40]);
        }
        let side = normalise(cross(
            d,
            if d[2].abs() < 0.9 {
                [0.0, 0.0, 1.0]
            } else {
                [1.0, 0.0, 0.0]
            },
        ));
        for i in 0..40 {
            let s = i as f32 / 40.0 * 0.03;
            for sign in [-1.0, 1.0] {
                p.extend_from_slice(&[
                    t.position[0] - d[0] * s + sign * side[0] * s * 0.6,
                    t.position[1] - d[1] * s + sign * side[1] * s * 0.6,
                    t.position[2] - d[2] * s + sign * side[2] * s * 0.6,
                ]);
                c.extend_from_slice(&[255, 40, 40]);
            }
        }
    }
    (p, c)
}

/// The WebGL2 renderer of one canvas.
pub struct View {
    gl: Gl,
    canvas: HtmlCanvasElement,
    program: WebGlProgram,
    vao: WebGlVertexArrayObject,
    positions: WebGlBuffer,
    colours: WebGlBuffer,
    view_projection: Option<WebGlUniformLocation>,
    point_size: Option<WebGlUniformLocation>,
    count: i32,
    pub orbit: Orbit,
}

impl std::fmt::Debug for View {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("View").field("count", &self.count).finish()
    }
}

fn compile(gl: &Gl, kind: u32, source: &str) -> Result<web_sys::WebGlShader, String> {
    let shader = gl.create_shader(kind).ok_or("no shader")?;
    gl.shader_source(&shader, source);
    gl.compile_shader(&shader);
    if gl.get_shader_parameter(&shader, Gl::COMPILE_STATUS).as_bool() == Some(true) {
        Ok(shader)
    } else {
        Err(gl.get_shader_info_log(&shader).unwrap_or_default())
    }
}

impl View {
    /// A renderer on `canvas`, or why the browser cannot give one (no WebGL2).
    pub fn new(canvas: HtmlCanvasElement) -> Result<Self, String> {
        let gl: Gl = canvas
            .get_context("webgl2")
            .map_err(|_| "WebGL2 is not available".to_owned())?
            .ok_or("WebGL2 is not available")?
            .dyn_into()
            .map_err(|_| "not a WebGL2 context".to_owned())?;
        let vs = compile(&gl, Gl::VERTEX_SHADER, VERTEX)?;
        let fs = compile(&gl, Gl::FRAGMENT_SHADER, FRAGMENT)?;
        let program = gl.create_program().ok_or("no program")?;
        gl.attach_shader(&program, &vs);
        gl.attach_shader(&program, &fs);
        gl.link_program(&program);
        if gl.get_program_parameter(&program, Gl::LINK_STATUS).as_bool() != Some(true) {
            return Err(gl.get_program_info_log(&program).unwrap_or_default());
        }
        let vao = gl.create_vertex_array().ok_or("no vertex array")?;
        gl.bind_vertex_array(Some(&vao));
        let positions = gl.create_buffer().ok_or("no buffer")?;
        gl.bind_buffer(Gl::ARRAY_BUFFER, Some(&positions));
        gl.enable_vertex_attrib_array(0);
        gl.vertex_attrib_pointer_with_i32(0, 3, Gl::FLOAT, false, 0, 0);
        let colours = gl.create_buffer().ok_or("no buffer")?;
        gl.bind_buffer(Gl::ARRAY_BUFFER, Some(&colours));
        gl.enable_vertex_attrib_array(1);
        gl.vertex_attrib_pointer_with_i32(1, 3, Gl::UNSIGNED_BYTE, true, 0, 0);
        let view_projection = gl.get_uniform_location(&program, "view_projection");
        let point_size = gl.get_uniform_location(&program, "point_size");
        Ok(Self {
            gl,
            canvas,
            program,
            vao,
            positions,
            colours,
            view_projection,
            point_size,
            count: 0,
            orbit: Orbit::default(),
        })
    }

    /// Replace the points drawn.
    pub fn upload(&mut self, positions: &[f32], colours: &[u8]) {
        let gl = &self.gl;
        gl.bind_buffer(Gl::ARRAY_BUFFER, Some(&self.positions));
        // SAFETY-free: a view into wasm memory, copied by WebGL before anything allocates.
        let p = js_sys::Float32Array::from(positions);
        gl.buffer_data_with_array_buffer_view(Gl::ARRAY_BUFFER, &p, Gl::DYNAMIC_DRAW);
        gl.bind_buffer(Gl::ARRAY_BUFFER, Some(&self.colours));
        let c = js_sys::Uint8Array::from(colours);
        gl.buffer_data_with_array_buffer_view(Gl::ARRAY_BUFFER, &c, Gl::DYNAMIC_DRAW);
        self.count = (positions.len() / 3) as i32;
    }

    pub fn draw(&self) {
        let gl = &self.gl;
        let w = self.canvas.client_width().max(1) as u32;
        let h = self.canvas.client_height().max(1) as u32;
        let ratio = web_sys::window().map(|w| w.device_pixel_ratio()).unwrap_or(1.0);
        let (pw, ph) = ((f64::from(w) * ratio) as u32, (f64::from(h) * ratio) as u32);
        if self.canvas.width() != pw || self.canvas.height() != ph {
            self.canvas.set_width(pw);
            self.canvas.set_height(ph);
        }
        gl.viewport(0, 0, pw as i32, ph as i32);
        gl.clear_color(0.07, 0.08, 0.1, 1.0);
        gl.enable(Gl::DEPTH_TEST);
        gl.clear(Gl::COLOR_BUFFER_BIT | Gl::DEPTH_BUFFER_BIT);
        gl.use_program(Some(&self.program));
        gl.bind_vertex_array(Some(&self.vao));
        let m = self.orbit.matrix(pw as f32 / ph as f32);
        gl.uniform_matrix4fv_with_f32_array(self.view_projection.as_ref(), false, &m);
        gl.uniform1f(self.point_size.as_ref(), 6.0 * ratio as f32);
        gl.draw_arrays(Gl::POINTS, 0, self.count);
    }
}
