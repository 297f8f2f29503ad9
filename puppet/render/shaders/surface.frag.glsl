#version 330 core
in vec3 v_view_pos;
in vec3 v_view_normal;
in vec4 v_paint;
out vec4 f_color;

uniform sampler2D u_paint;   // albedo (linear) and specular mask, over the rest face's (|x|, y)
uniform vec4 u_paint_box;    // |x| and y of the map's corner, and its width and height (mm)

void main() {
    vec3 n = normalize(v_view_normal);
    if (!gl_FrontFacing) n = -n;
    vec3 v = normalize(-v_view_pos);
    vec2 uv = (vec2(abs(v_paint.x), v_paint.y) - u_paint_box.xy) / u_paint_box.zw;
    vec4 paint = texture(u_paint, uv);
    vec3 albedo = paint.rgb;  // linearised when the map is made: no per-pixel pow
    float spec_mask = paint.a * 2.5;

    // lights in view space, so the face stays lit as the camera orbits
    vec3 key_dir = normalize(vec3(-0.45, 0.55, 0.70));
    vec3 fill_dir = normalize(vec3(0.75, 0.05, 0.55));
    vec3 rim_dir = normalize(vec3(0.30, 0.45, -0.85));
    vec3 key = vec3(1.00, 0.93, 0.84) * 2.2;
    vec3 fill = vec3(0.55, 0.66, 0.86) * 0.75;
    vec3 rim = vec3(0.90, 0.92, 1.00) * 0.6;
    float wrap = 0.25;
    float dk = max((dot(n, key_dir) + wrap) / (1.0 + wrap), 0.0);
    float df = max((dot(n, fill_dir) + wrap) / (1.0 + wrap), 0.0);
    vec3 sky = vec3(0.36, 0.40, 0.48), ground = vec3(0.20, 0.15, 0.12);
    vec3 ambient = mix(ground, sky, 0.5 + 0.5 * n.y) * 0.35;
    vec3 diffuse = albedo * (key * dk + fill * df + ambient);
    vec3 h = normalize(key_dir + v);
    float spec = pow(max(dot(n, h), 0.0), 28.0) * 0.10 * spec_mask * step(0.0, dot(n, key_dir));
    float f1 = 1.0 - max(dot(n, v), 0.0);
    float fres = f1 * f1 * f1;
    vec3 edge = rim * fres * max(dot(n, rim_dir) + 0.6, 0.0) * 0.5 + albedo * fres * 0.25;
    vec3 color = diffuse + key * spec + edge;
    color = color / (1.0 + 0.15 * color);           // a gentle shoulder instead of clipping
    f_color = vec4(pow(clamp(color, 0.0, 1.0), vec3(1.0 / 2.2)), 1.0);
}
