#version 330 core
// the face views drawn at a lower resolution, stretched (bilinear) over their viewports in the window
uniform sampler2D u_image;
uniform vec4 u_source;  // the rectangle of the image the viewport shows, in texture coordinates (x, y, w, h)
uniform vec4 u_clamp;   // the small view's texel centres at its corners (x0, y0, x1, y1): sampling stays inside it
in vec2 v_uv;
out vec4 f_color;
void main() {
    vec2 uv = clamp(u_source.xy + v_uv * u_source.zw, u_clamp.xy, u_clamp.zw);
    f_color = vec4(texture(u_image, uv).rgb, 1.0);
}
