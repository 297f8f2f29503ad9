#version 330 core
#include "basis.inc.glsl"

out vec3 v_world;            // captured by transform feedback: the vertex, then its (unnormalised) normal
out vec3 v_normal;

void main() {
    int base = gl_VertexID * 3 * (u_k + 1);
    int m = base + 3 * u_k;
    vec3 p = texel(m), tu = texel(m + 1), tv = texel(m + 2);
    for (int i = 0; i < u_k; ++i) {
        float c = u_coeffs[i];
        int t = base + 3 * i;
        p += c * texel(t);
        tu += c * texel(t + 1);
        tv += c * texel(t + 2);
    }
    v_world = p;
    v_normal = cross(tu, tv);
}
