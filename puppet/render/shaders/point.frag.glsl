#version 330 core
uniform float u_size;
in vec3 g_color;
in vec2 g_offset;
out vec4 f_color;

void main() {
    float r = 0.5 * u_size;
    float d = length(g_offset);
    float a = clamp(r + 0.5 - d, 0.0, 1.0);
    if (a <= 0.0) discard;
    vec2 s = g_offset / r;
    vec3 n = vec3(s.x, -s.y, sqrt(max(1.0 - dot(s, s), 0.0)));
    vec3 l = normalize(vec3(-0.4, 0.5, 0.75));
    vec3 c = g_color * (0.35 + 0.75 * max(dot(n, l), 0.0));
    c += vec3(0.35) * pow(max(dot(n, normalize(l + vec3(0.0, 0.0, 1.0))), 0.0), 24.0);
    c = mix(c, g_color * 0.3, smoothstep(r - 0.4 - 0.12 * r, r - 0.1, d));   // a dark outline reads on skin too
    f_color = vec4(c, a);
}
