#version 330 core
uniform float u_size;
uniform vec4 u_tint;         // rgb multiplies the link colour, a is the opacity
in vec3 g_color;
in float g_across;
out vec4 f_color;

void main() {
    float a = clamp(0.5 * u_size + 0.5 - abs(g_across), 0.0, 1.0) * u_tint.a;
    if (a <= 0.0) discard;
    f_color = vec4(g_color * u_tint.rgb, a);
}
