#version 330 core
#include "background.inc.glsl"

uniform sampler2DMS u_image;  // the faces, premultiplied, over transparent
uniform int u_samples;
uniform vec4 u_viewports[2];  // (x, y, w, h) of each face's viewport, for its backdrop
uniform int u_n_viewports;
out vec4 f_color;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    vec4 sum = vec4(0.0);
    for (int i = 0; i < u_samples; ++i) sum += texelFetch(u_image, px, i);
    sum /= float(u_samples);
    vec4 vp = u_viewports[0];
    if (u_n_viewports > 1 && gl_FragCoord.x >= u_viewports[1].x) vp = u_viewports[1];
    vec3 back = studio_background((gl_FragCoord.xy - vp.xy) / vp.zw, vp.z / vp.w);
    f_color = vec4(sum.rgb + (1.0 - sum.a) * back, 1.0);
}
