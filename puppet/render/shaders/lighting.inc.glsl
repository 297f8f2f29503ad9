// the studio's lighting, shared by the surface shaders: lights in view space and the display curve.
// light_terms splits shade() into what multiplies the albedo, what the specular mask scales and what is added,
// so a vertex shader can light the vertices (VERTEX_LIGHT) and a fragment shader finish each pixel cheaply
// lights in view space, so the face stays lit as the camera orbits
const vec3 KEY_DIR = normalize(vec3(-0.45, 0.55, 0.70));
const vec3 FILL_DIR = normalize(vec3(0.75, 0.05, 0.55));
const vec3 RIM_DIR = normalize(vec3(0.30, 0.45, -0.85));
const vec3 KEY = vec3(1.00, 0.93, 0.84) * 2.2;
const vec3 FILL = vec3(0.55, 0.66, 0.86) * 0.75;
const vec3 RIM = vec3(0.90, 0.92, 1.00) * 0.6;
const float SHININESS = 28.0;  // the specular lobe of every surface but the eyes' glints

// Lambert with a little Blinn-Phong: a warm key, a cool fill, a rim and a sky/ground ambient (linear light),
// for unit normal n and direction to the eye v: the light is albedo * lit + spec_mask * gloss * KEY + rim * RIM
void light_terms(vec3 n, vec3 v, out vec3 lit, out float gloss, out float rim) {
    float wrap = 0.25;
    float dk = max((dot(n, KEY_DIR) + wrap) / (1.0 + wrap), 0.0);
    float df = max((dot(n, FILL_DIR) + wrap) / (1.0 + wrap), 0.0);
    vec3 sky = vec3(0.36, 0.40, 0.48), ground = vec3(0.20, 0.15, 0.12);
    vec3 ambient = mix(ground, sky, 0.5 + 0.5 * n.y) * 0.35;
    vec3 h = normalize(KEY_DIR + v);
    float f1 = 1.0 - max(dot(n, v), 0.0);
    float fres = f1 * f1 * f1;
    lit = KEY * dk + FILL * df + ambient + fres * 0.25;
    gloss = pow(max(dot(n, h), 0.0), SHININESS) * 0.10 * step(0.0, dot(n, KEY_DIR));  // of the key light
    rim = fres * max(dot(n, RIM_DIR) + 0.6, 0.0) * 0.5;  // of the rim light
}

vec3 shade(vec3 albedo, float spec_mask, vec3 n, vec3 v) {
    vec3 lit;
    float gloss, rim;
    light_terms(n, v, lit, gloss, rim);
    return albedo * lit + KEY * (gloss * spec_mask) + RIM * rim;
}

// linear light to the sRGB written out, with a gentle shoulder instead of clipping
vec3 display(vec3 color) {
    color = clamp(color / (1.0 + 0.15 * color), 0.0, 1.0);
#if VERTEX_LIGHT
    // x^(1/2.2) as sqrt(x) times a cubic in sqrt(x), within 0.64 of one level in 255: three pows a pixel are
    // a software rasteriser's dearest arithmetic
    vec3 r = sqrt(color);
    return r * (1.32279366 + r * (-0.97404408 + r * (1.14850355 + r * -0.49975035)));
#else
    return pow(color, vec3(1.0 / 2.2));
#endif
}
