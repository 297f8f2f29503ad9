#version 330 core
// DETAIL picks the variant (puppet.render.paint.DETAILS): 0 the plain surface, 1 the iris, 2 the cornea over the
// sclera, 3 the lashes; each is its own program (with_defines), so no fragment pays for the others' branches
#ifndef DETAIL
#define DETAIL 0
#endif
#ifndef VERTEX_LIGHT  // 1: the plain surface lit at its vertices (surface.vert.glsl), each pixel only finished
#define VERTEX_LIGHT 0
#endif
in vec3 v_view_pos;
in vec3 v_view_normal;
in vec4 v_paint;
in vec4 v_material;
in vec4 v_detail;
#if VERTEX_LIGHT
in vec3 v_lit;
in float v_gloss;
in float v_rim;
#endif
out vec4 f_color;

uniform sampler2D u_paint;   // albedo (linear) and specular mask, over the rest face's (|x|, y)
uniform vec4 u_paint_box;    // |x| and y of the map's corner, and its width and height (model units)
#if VERTEX_LIGHT && DETAIL == 0
uniform float u_paint_lod;   // the map's mip level for the whole face this frame (its texels to a pixel there)
#endif

#include "lighting.inc.glsl"

#if DETAIL == 1
// the iris at p (in iris radii from the gaze axis): radial fibres, a light collarette, a dark limbal ring and
// the pupil (its radius in iris radii); beyond the iris the dark rim seen through the edge of the cornea, and
// black inside the eyeball (seen through the pupil, a hole in the kit's iris)
vec3 iris(vec2 p, float pupil, vec3 base) {
    float r = length(p);
    float a = atan(p.y, p.x);
    float aa = max(fwidth(r), 1e-4);
    float fibre = 0.5 + 0.5 * sin(a * 41.0 + 2.5 * sin(a * 7.0 + r * 9.0));
    vec3 c = base * (0.70 + 0.45 * fibre * smoothstep(pupil, 1.0, r));
    c = mix(c, base * 1.9, 0.55 * (1.0 - smoothstep(0.0, 0.25, abs(r - pupil * 1.6))));  // collarette
    c *= 1.0 - 0.65 * smoothstep(0.72, 1.0, r);                                            // limbal ring
    c = mix(vec3(0.004), c, smoothstep(pupil - aa, pupil + aa, r));                        // pupil
    return r > 1.0 ? base * 0.25 * (1.0 - smoothstep(1.2, 1.6, r)) : c;
}
#endif

void main() {
    vec3 n = normalize(v_view_normal);
    if (!gl_FrontFacing) n = -n;
    vec3 v = normalize(-v_view_pos);
    vec2 uv = (vec2(abs(v_paint.x), v_paint.y) - u_paint_box.xy) / u_paint_box.zw;
#if VERTEX_LIGHT && DETAIL == 0
    vec4 paint = textureLod(u_paint, uv, u_paint_lod);  // linearised when the map is made: no per-pixel pow
#else
    vec4 paint = texture(u_paint, uv);  // linearised when the map is made: no per-pixel pow
#endif
    vec3 albedo = mix(v_material.rgb, paint.rgb, v_paint.w);
    float spec_mask = mix(v_material.a, paint.a * 2.5, v_paint.w);

#if DETAIL == 1  // the iris, under the clear cornea
    albedo = iris(v_detail.yz, v_detail.w, albedo);
    f_color = vec4(display(shade(albedo, spec_mask, n, v)), 1.0);
#elif DETAIL == 2  // the eyeball's outer shell: sclera, clear over the iris, wet all over
    {
        float r = length(v_detail.yz);
        float aa = max(fwidth(r), 1e-4);
        float opacity = smoothstep(1.0 - aa, 1.12 + aa, r);
        vec3 lit = shade(albedo, spec_mask, n, v) * opacity;
        vec3 h = normalize(KEY_DIR + v);
        float glint = pow(max(dot(n, h), 0.0), 400.0) * 3.0 + pow(max(dot(n, normalize(FILL_DIR + v)), 0.0), 300.0);
        float f1 = 1.0 - max(dot(n, v), 0.0);
        vec3 wet = vec3(glint) + vec3(0.05) * f1 * f1;
        f_color = vec4(display(lit + wet), opacity);  // premultiplied: drawn "over" (ONE, ONE_MINUS_SRC_ALPHA)
    }
#elif DETAIL == 3  // lash strands on the lash cards: dense at the root, tapering, fading at the tip
    {
        float t = clamp(v_detail.z, 0.0, 1.0);
        bool lower = v_detail.w < 0.0;  // the lower lid's cards: sparser and shorter
        float card = abs(v_detail.w);
        float s = v_detail.y / (lower ? 0.9 : 0.5) + 0.37 * card + 0.25 * sin(v_detail.y * 1.9 + card);
        float d = abs(fract(s) - 0.5);
        float width = mix(0.40, 0.08, t);
        float aa = max(fwidth(s), 1e-4);
        float cover = (1.0 - smoothstep(0.5 * width - 0.5 * aa, 0.5 * width + 0.5 * aa, d)) * min(1.0, width / aa);
        float tip = lower ? 0.5 : 1.0;
        cover *= (lower ? 0.6 : 1.0) * (1.0 - smoothstep(0.4 * tip, tip, t));
        cover = max(cover, (lower ? 0.25 : 1.0) * (1.0 - smoothstep(0.03, 0.12, t)));
        float lit = 0.5 + 0.8 * max(dot(n, KEY_DIR), 0.0);  // no rim or fill: a lash stays dark against the eye
        f_color = vec4(display(albedo * lit) * cover, cover);
    }
#elif VERTEX_LIGHT
    f_color = vec4(display(albedo * v_lit + KEY * (v_gloss * spec_mask) + RIM * v_rim), 1.0);
#else
    f_color = vec4(display(shade(albedo, spec_mask, n, v)), 1.0);
#endif
}
