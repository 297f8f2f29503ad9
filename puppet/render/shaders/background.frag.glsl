#version 330 core
#include "background.inc.glsl"

uniform float u_aspect;
in vec2 v_uv;
out vec4 f_color;
void main() {
    f_color = vec4(studio_background(v_uv, u_aspect), 1.0);
}
