#version 330 core
layout(points) in;
layout(triangle_strip, max_vertices = 4) out;
uniform vec2 u_viewport;
uniform float u_size;        // dot diameter in pixels
in vec3 v_color[];
out vec3 g_color;
out vec2 g_offset;           // pixels from the dot's centre

void main() {
    vec4 c = gl_in[0].gl_Position;
    if (c.w <= 0.0) return;
    float r = 0.5 * u_size + 1.0;
    for (int i = 0; i < 4; ++i) {
        vec2 o = vec2(i % 2 == 0 ? -r : r, i < 2 ? -r : r);
        gl_Position = c + vec4(o / (0.5 * u_viewport) * c.w, 0.0, 0.0);
        g_color = v_color[0];
        g_offset = o;
        EmitVertex();
    }
    EndPrimitive();
}
