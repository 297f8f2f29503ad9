#version 330 core
// the face views drawn at a lower resolution, stretched (bilinear) over their viewports in the window
uniform sampler2D u_image;
uniform vec4 u_source;  // the view's rectangle in the image, in texture coordinates (x, y, w, h)
uniform vec2 u_texel;   // one texel, in texture coordinates: sampling stays half of one inside the rectangle
in vec2 v_uv;
out vec4 f_color;
void main() {
    vec2 uv = clamp(u_source.xy + v_uv * u_source.zw, u_source.xy + 0.5 * u_texel,
                    u_source.xy + u_source.zw - 0.5 * u_texel);
    f_color = vec4(texture(u_image, uv).rgb, 1.0);
}
