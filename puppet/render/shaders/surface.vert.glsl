#version 330 core
#ifndef VERTEX_LIGHT  // 1: light each vertex here, for a fragment shader that only finishes the pixel
#define VERTEX_LIGHT 0
#endif
uniform mat4 u_view;
uniform mat4 u_proj;
in vec3 in_pos;
in vec3 in_normal;
in vec4 in_paint;            // rest-face position (model units); w: how much the painted map applies
in vec4 in_material;         // linear albedo and specular weight, where the map does not apply
in vec4 in_detail;           // the pattern drawn on the surface (0 none) and its coordinates
out vec3 v_view_pos;
out vec3 v_view_normal;
out vec4 v_paint;
out vec4 v_material;
out vec4 v_detail;
#if VERTEX_LIGHT
#include "lighting.inc.glsl"
out vec3 v_lit;              // light_terms at the vertex: what multiplies the albedo,
out float v_gloss;           // the key's highlight, which the specular mask scales,
out float v_rim;             // and the rim light
#endif

void main() {
    vec4 vp = u_view * vec4(in_pos, 1.0);
    v_view_pos = vp.xyz;
    v_view_normal = mat3(u_view) * in_normal;
    v_paint = in_paint;
    v_material = in_material;
    v_detail = in_detail;
#if VERTEX_LIGHT
    vec3 n = normalize(v_view_normal);
    vec3 v = normalize(-vp.xyz);
    if (dot(n, v) < 0.0) n = -n;  // the side seen, as gl_FrontFacing turns it per pixel
    light_terms(n, v, v_lit, v_gloss, v_rim);
#endif
    gl_Position = u_proj * vp;
}
