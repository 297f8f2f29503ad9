
uniform vec3 u_top;
uniform vec3 u_bottom;

// the studio backdrop at uv (0..1 over one face's viewport): a vertical gradient, a vignette, a soft glow
vec3 studio_background(vec2 uv, float aspect) {
    vec3 c = mix(u_bottom, u_top, smoothstep(0.0, 1.0, uv.y));
    vec2 d = (uv - vec2(0.5, 0.55)) * vec2(aspect, 1.0);
    c *= 1.0 - 0.35 * smoothstep(0.25, 0.95, length(d));
    c += 0.05 * (1.0 - smoothstep(0.0, 0.55, length(d)));
    return c;
}
