#version 330 core
layout(lines) in;
layout(triangle_strip, max_vertices = 4) out;
uniform vec2 u_viewport;
uniform float u_size;        // line width in pixels
in vec3 v_color[];
out vec3 g_color;
out float g_across;          // pixels from the line's centre

void main() {
    vec4 a = gl_in[0].gl_Position, b = gl_in[1].gl_Position;
    if (a.w <= 0.0 || b.w <= 0.0) return;
    vec2 half_vp = 0.5 * u_viewport;
    vec2 d = (b.xy / b.w - a.xy / a.w) * half_vp;
    float len = length(d);
    d = len > 1e-6 ? d / len : vec2(1.0, 0.0);
    float hw = 0.5 * u_size + 1.0;
    vec2 off = vec2(-d.y, d.x) * hw / half_vp;
    vec4 pa[2] = vec4[2](a, b);
    for (int i = 0; i < 2; ++i) {
        for (int s = -1; s <= 1; s += 2) {
            gl_Position = pa[i] + vec4(off * float(s) * pa[i].w, 0.0, 0.0);
            g_color = v_color[i];
            g_across = float(s) * hw;
            EmitVertex();
        }
    }
    EndPrimitive();
}
