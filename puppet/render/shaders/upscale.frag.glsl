#version 330 core
// a face view drawn at a lower resolution into a texture of its own, stretched (bilinear) over the window
uniform sampler2D u_image;  // clamped to its edges: sampling stays inside the view
uniform vec4 u_source;      // the rectangle of the view the viewport shows, in texture coordinates (x, y, w, h)
in vec2 v_uv;
out vec4 f_color;
void main() {
    f_color = vec4(texture(u_image, u_source.xy + v_uv * u_source.zw).rgb, 1.0);
}
