#version 330 core
#include "basis.inc.glsl"

out vec3 v_world;            // captured by transform feedback

void main() {
    int base = gl_VertexID * (u_k + 1);
    vec3 p = texel(base + u_k);
    for (int i = 0; i < u_k; ++i) p += u_coeffs[i] * texel(base + i);
    v_world = p;
}
